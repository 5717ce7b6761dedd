"""LLM-made causal models in a grid: elicited once, stored with prompt and answers, reused on resume."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
from experiment_helpers import write_config

from causalplan.errors import ConfigError
from causalplan.experiments import Store, load_config, run_experiment
from causalplan.experiments.elicitations import model_from_row
from causalplan.llm.backends.scripted import ScriptedBackend
from causalplan.objects import CausalModel, Task, load_object
from causalplan.objects.basu2025 import parse_line

FIXTURE = Path(__file__).resolve().parents[1] / "fixtures" / "elicit_answers.json"
EXPERT_ONLY = json.dumps(['{"connections": [["Backplate", "Lamp_body"], ["Lamp_body", "Lightbulb"], ["Lightbulb", "Cord"]]}'])


def _config(tmp_path: Path) -> tuple[Path, Path]:
    script = tmp_path / "answers.json"
    shutil.copy(FIXTURE, script)
    path = write_config(tmp_path / "c.yaml", objects=["wall_lamp"], tasks=["assembly", "troubleshooting"], runs=1,
                        planners=[{"name": "greedy"}, {"name": "random"}], causal_model=["expert", f"llm:scripted:{script}"])
    return path, script


def test_the_grid_stores_the_elicitation_and_a_resume_reuses_it(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    path, script = _config(tmp_path)
    spec = f"scripted:{script}"
    store = tmp_path / "r.sqlite"
    run_experiment(load_config(path), store, workers=1, progress=False, limit=2)
    rows = {r["task"]: r for r in Store(store).elicitations("t")}
    assert set(rows) == {"assembly", "troubleshooting"}
    a = rows["assembly"]
    assert (a["object"], a["spec"], a["seed"], a["model"]) == ("wall_lamp", spec, 11, f"llm:{spec}")
    assert a["line"] == "Backplate,Lamp_body|Lamp_body,Lightbulb"  # the hallucinated Switch is dropped
    assert [m["role"] for m in a["prompts"]] == ["system", "user"]
    assert "which pairs of parts connect" in a["prompts"][0]["content"]
    assert a["prompts"][1]["content"].startswith("Parts: Backplate, Lamp_body, Lightbulb, Cord")
    assert "Problem:" in rows["troubleshooting"]["prompts"][1]["content"]
    assert a["raw"] == json.loads(FIXTURE.read_text(encoding="utf-8"))
    assert a["parsed"][0]["status"] == "partial" and a["parsed"][0]["hallucinated"] == ["Switch"]
    m = a["metrics"]
    assert (m["precision"], m["recall"], m["true_positives"], m["reference"]) == (1.0, pytest.approx(2 / 3), 2, "expert")
    assert m["f1"] == pytest.approx(0.8) and m["jaccard"] == pytest.approx(2 / 3)
    assert rows["troubleshooting"]["metrics"]["f1"] == 0.0  # two connections; the expert's causes are Cord, Lightbulb, their link

    # the resume plans with the stored model and asks the scripted backend nothing, although its file changed
    script.write_text(EXPERT_ONLY, encoding="utf-8")

    def not_again(self: ScriptedBackend, request: object) -> object:
        raise AssertionError("the scripted backend was asked again")

    monkeypatch.setattr(ScriptedBackend, "generate", not_again)
    before = Store(store).elicitations("t")
    summary = run_experiment(load_config(path), store, workers=1, progress=False)
    assert summary.played == summary.total - 2
    assert Store(store).elicitations("t") == before  # same rows, not rewritten
    llm_rows = [r for r in Store(store).episodes("t") if r["axes"]["causal_model"] == f"llm:{spec}"]
    assert len(llm_rows) == 1 + 3  # assembly, and troubleshooting's three faults (greedy only: random uses no HCM)
    digests = {r["task"]: r["digest"] for r in before}
    assert all(r["causal_model"]["digest"] == digests[r["task"]] for r in llm_rows)

    # a new store elicits afresh, from the changed file: the stored row is what kept the resume on the old model
    monkeypatch.undo()
    run_experiment(load_config(path), tmp_path / "new.sqlite", workers=1, progress=False, limit=1)
    fresh = {r["task"]: r for r in Store(tmp_path / "new.sqlite").elicitations("t")}
    assert fresh["assembly"]["line"] == "Backplate,Lamp_body|Lamp_body,Lightbulb|Lightbulb,Cord"
    assert fresh["assembly"]["metrics"]["f1"] == 1.0 and fresh["assembly"]["digest"] != digests["assembly"]


def test_the_row_written_first_wins_and_is_read_back(tmp_path: Path) -> None:
    path, _ = _config(tmp_path)
    exp = load_config(path)
    st = Store(tmp_path / "r.sqlite")
    st.register(exp)
    row = {"experiment_id": "t", "object": "wall_lamp", "task": "assembly", "spec": "x", "seed": 11, "model": "llm:x",
           "line": "Backplate,Lamp_body", "digest": "", "prompts": [{"role": "user", "content": "p"}], "raw": ["a"],
           "parsed": [], "metrics": {"f1": 0.5}, "settings": {}}
    wall = load_object("wall_lamp")
    with pytest.raises(ConfigError, match="digest"):  # a row whose line does not give its digest is refused
        model_from_row(wall, {**row})
    row["digest"] = CausalModel("llm:x", Task.ASSEMBLY, parse_line(row["line"], wall, Task.ASSEMBLY, "t")).digest()
    first = st.add_elicitation(row)
    second = st.add_elicitation({**row, "line": "Lamp_body,Lightbulb", "raw": ["b"]})  # another run, a moment later
    assert second == first and second["raw"] == ["a"] and len(st.elicitations()) == 1
    model = model_from_row(wall, second)
    assert model.name == "llm:x" and {a.label for a in model.attributes} == {"Backplate-Lamp_body"}
    assert st.elicitation("t", "wall_lamp", "assembly", "x", 12) is None  # another seed is another elicitation
