"""The report's grid-axes section: drawn when the store has the axes, absent otherwise."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest
from report_helpers import make_store

from causalplan.objects.basu2025 import data_dir
from causalplan.report import build_report


def _has_data() -> bool:
    try:
        data_dir()
    except Exception:
        return False
    return True


@pytest.mark.skipif(not _has_data(), reason="Basu et al.'s files (../shared/basu2025) are not here")
def test_axis_figures_exist_when_the_store_has_the_axes(tmp_path: Path) -> None:
    script = tmp_path / "answers.json"
    script.write_text(json.dumps(['{"next_step": {"action": "Replace", "parts": ["Cord"]}}'] * 12), encoding="utf-8")
    store = make_store(
        tmp_path / "axes", name="axes", objects=["wall_lamp"], runs=2, causal_model=["expert", "none", "crowd:3"],
        alpha=[0.7, 0.9], beta=[0.3, 0.7],
        planners=[{"name": "greedy"}, {"name": "greedy", "label": "evolving", "options": {"evolve": True}}, {"name": "random"},
                  {"name": "llm+hcm", "options": {"llm": f"scripted:{script}"}}],
        comparisons=None,
    )
    result = build_report(store, tmp_path / "out")
    html = result.html.read_text(encoding="utf-8")
    for stem in ("fig_participants_assembly", "fig_alpha_troubleshooting", "fig_evolve_troubleshooting",
                 "fig_alpha_beta_assembly", "fig_alpha_beta_troubleshooting"):
        assert (tmp_path / "out" / f"{stem}.svg").is_file()
        assert re.search(rf'<figure class="plot axis" id="{stem}"[^>]*><div class="figscroll"><svg', html), stem
    assert 'id="causal-models"' in html and "crowd mean %" in html
    table = (tmp_path / "out" / "causal_models.csv").read_text(encoding="utf-8").splitlines()
    assert table[0].startswith("task,object,planner,expert,crowd_participants,crowd_mean,crowd_se")
    assert any(",greedy α=0.9," in line and ",3," in line for line in table)  # 3 participants beside the expert
    best = (tmp_path / "out" / "alpha_beta_best.csv").read_text(encoding="utf-8").splitlines()
    assert len(best) == 3 and best[1].startswith("assembly,llm+hcm,")
    assert 'id="best-cells"' in html
    assert "## Per causal model" in (tmp_path / "out" / "report.md").read_text(encoding="utf-8")


def test_no_axis_section_without_axes(report_store: Path, tmp_path: Path) -> None:
    html = build_report(report_store, tmp_path / "out").html.read_text(encoding="utf-8")
    assert 'id="axes-section"' not in html and not list((tmp_path / "out").glob("fig_alpha_*"))


def test_the_headline_pairs_each_causal_model_with_the_baseline_episode() -> None:
    from causalplan.report.tables import compare

    def row(label: str, model: str, run: int, reward: float) -> dict:
        return {"planner_label": label, "object": "wall_lamp", "task": "assembly", "fault": None, "run_index": run,
                "reward_pct": reward, "axes": {"causal_model": model}}

    rows = [row("pomcp", "expert", r, 50.0) for r in range(3)]
    rows += [row("pomcp+hcm", m, r, 50.0 + 10 * k) for r in range(3) for k, m in enumerate(["expert", "crowd#1", "crowd#2"])]
    (c,) = compare(rows, "pomcp+hcm", "pomcp")
    assert c.pairs == 9 and c.diff_mean == 10.0  # every model's episode against the one baseline episode of its cell
    same = rows + [row("pomcp", m, r, 50.0) for r in range(3) for m in ["crowd#1", "crowd#2"]]
    (c,) = compare(same, "pomcp+hcm", "pomcp")
    assert c.pairs == 9  # both sides have every model: pairs of equal models


def test_llm_made_models_show_their_f1_beside_the_reward(report_store: Path, tmp_path: Path) -> None:
    """With a stored elicitation the report has the quality table (edge F1 vs the expert's) beside reward."""
    import re

    from causalplan.experiments import Store

    fixture = Path(__file__).resolve().parents[1] / "fixtures" / "elicit_answers.json"
    spec = f"llm:scripted:{fixture}"
    store = make_store(tmp_path / "llm", name="llm", objects=["wall_lamp"], runs=2, causal_model=["expert", spec],
                       planners=[{"name": "greedy"}, {"name": "random"}], comparisons=None)
    result = build_report(store, tmp_path / "out")
    html = result.html.read_text(encoding="utf-8")
    assert 'id="llm-model-table"' in html and "<th>F1</th>" in html
    rows = {(r["task"], r["planner"], r["causal_model"]): r for r in result.llm_models}
    assert set(rows) == {(t, "greedy", m) for t in ("assembly", "troubleshooting") for m in ("expert", spec)}
    made = rows[("assembly", "greedy", spec)]
    assert (made["f1"], made["precision"], made["hallucinated"], made["edges"]) == (0.8, 1.0, 1, 2)
    stored = [e["reward_pct"] for e in Store(store).episodes("llm") if e["axes"]["causal_model"] == spec
              and e["task"] == "assembly"]
    assert made["episodes"] == 2 and made["reward_pct"] == pytest.approx(sum(stored) / 2, abs=1e-3)
    expert = rows[("assembly", "greedy", "expert")]
    assert expert["f1"] == 1.0 and made["vs_expert_pp"] == pytest.approx(made["reward_pct"] - expert["reward_pct"], abs=2e-3)
    # in the page: the LLM-made model's row shows F1 0.80 and, further on, its reward
    row = re.search(r"<tr><td>assembly</td><td>wall_lamp</td><td>greedy</td><td>llm:scripted:[^<]*</td>(.*?)</tr>", html)
    assert row is not None
    cells = re.findall(r'<td class="num">([^<]*)</td>', row.group(1))
    assert cells[4] == "0.80" and cells[7] == f"{made['reward_pct']:.1f}"
    assert "Backplate,Lamp_body|Lamp_body,Lightbulb" in html  # the stored model line, with its raw answer
    assert "## Causal models written by an LLM" in (tmp_path / "out" / "report.md").read_text(encoding="utf-8")
    assert (tmp_path / "out" / "llm_models.csv").read_text(encoding="utf-8").startswith("task,object,planner,causal_model,")
    # and the per-causal-model table gets the LLM-made models' F1 beside their reward
    models = (tmp_path / "out" / "causal_models.csv").read_text(encoding="utf-8").splitlines()
    assert models[0].endswith(",llm,none,llm_f1")
    assert any(line.startswith("assembly,wall_lamp,greedy,") and line.endswith(",0.8") for line in models)
    assert "<th>LLM-made F1</th>" in html and "<td>0.80</td>" in html
    plain = build_report(report_store, tmp_path / "plain").html.read_text(encoding="utf-8")
    assert 'id="llm-models"' not in plain and not (tmp_path / "plain" / "llm_models.csv").exists()
