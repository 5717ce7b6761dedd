"""The command line: traces, JSON records, and one-line errors with exit status 2."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from causalplan.cli import app
from causalplan.planners.record import EpisodeRecord

runner = CliRunner()


def invoke(*args: str):
    return runner.invoke(app, list(args))


def test_objects_lists_the_catalogue() -> None:
    out = invoke("objects").output
    for name in ("wall_lamp", "desk_lamp", "flashlight", "kerosene_lamp", "bicycle", "sink", "toilet"):
        assert name in out


def test_show_prints_parts_functions_and_models() -> None:
    out = invoke("show", "wall_lamp").output
    assert "Support elevation and stability" in out and "lampbody" in out
    assert "causal model expert" in out and "No light is being produced" in out


def test_run_prints_trace_and_both_units() -> None:
    r = invoke("run", "--object", "wall_lamp", "--task", "troubleshooting", "--planner", "oracle", "--fault", "Cord")
    assert r.exit_code == 0, r.output
    assert "STEP   1  Replace(Cord)" in r.output
    assert "reward 10 / 10 (100.0 %); Basu et al. units 9 / 9 (100.0 %)" in r.output


def test_run_json_one_record_per_episode() -> None:
    r = invoke("run", "--object", "wall_lamp", "--task", "troubleshooting", "--planner", "greedy",
               "--all-faults", "--runs", "2", "--seed", "5", "--json")
    assert r.exit_code == 0, r.output
    records = [json.loads(line) for line in r.output.splitlines()]
    assert len(records) == 6  # 3 faults x 2 runs
    assert {rec["seed"] for rec in records} == {5, 6}
    keys = {"object", "task", "planner", "fault", "seed", "n_steps", "steps", "reward", "reward_pct", "basu_reward"}
    assert keys <= set(records[0]) and "trajectory" not in records[0]  # the Python names, as the library's record
    assert sum(rec["reward"] for rec in records) / sum(rec["max_reward"] for rec in records) == pytest.approx(0.9)
    # the same typed record as the store: it reads back, and says what produced it
    record = EpisodeRecord.from_row(records[0])
    assert record.steps[0].info.type == "greedy" and record.n_steps == records[0]["n_steps"] == len(records[0]["steps"])
    assert records[0]["planner_settings"] == {"alpha": 0.9, "prior": "hcm", "tie_break": "random"}
    assert records[0]["causal_model"]["name"] == "expert" and records[0]["provenance"]["causalplan"]
    assert records[0]["initial_belief"]["Cord"] == pytest.approx(0.9)


FIG8 = Path(__file__).resolve().parents[1] / "golden" / "wall_lamp_fig8_log.txt"
FIG8_ANSWERS = Path(__file__).resolve().parents[1] / "fixtures" / "fig8_answers.json"  # o3-mini's two answers


def _fig8_answers(tmp_path: Path) -> Path:
    return FIG8_ANSWERS


def test_run_json_says_what_produced_the_record(tmp_path: Path) -> None:
    r = invoke("run", "--object", "wall_lamp", "--task", "troubleshooting", "--planner", "llm+hcm", "--fault", "Lightbulb",
               "--llm", f"scripted:{_fig8_answers(tmp_path)}", "--beta", "0.6", "--alpha", "0.8", "--temperature", "0.2",
               "--json")
    assert r.exit_code == 0, r.output
    (line,) = r.stdout.splitlines()  # stdout: the record alone
    assert "LLM: paid" not in r.stderr  # scripted answers carry no tokens: no spend line
    row = json.loads(line)
    settings = row["planner_settings"]
    assert (settings["backend"], settings["beta"], settings["alpha"], settings["temperature"]) == ("scripted", 0.6, 0.8, 0.2)
    assert settings["constrained"] is False and settings["llm"].startswith("scripted:")
    # the backend's declared options, nothing of another backend's (OpenAI's base_url, reasoning_effort)
    assert settings["backend_options"] == {"file": str(_fig8_answers(tmp_path))}
    assert not {"base_url", "reasoning_effort"} & set(settings) and row["provenance"]["plugins"] == []
    assert row["causal_model"]["name"] == "expert" and {"git_commit", "source_sha256"} <= set(row["provenance"])
    record = EpisodeRecord.from_row(row)
    first = record.steps[0].info
    assert first.type == "hybrid" and first.case == 2 and first.llm.beta == 0.6  # type: ignore[union-attr]
    assert first.update.before == pytest.approx(0.2) and first.update.after == pytest.approx(0.4)  # type: ignore[union-attr]


def test_run_trace_prints_each_step_once(tmp_path: Path) -> None:
    answers = _fig8_answers(tmp_path)
    r = invoke("run", "--object", "wall_lamp", "--task", "troubleshooting", "--planner", "llm+hcm", "--fault", "Lightbulb",
               "--llm", f"scripted:{answers}", "-o", "tie_break=last")
    assert r.exit_code == 0, r.output
    lines = r.stdout.splitlines()  # the trace; the spend line is on stderr
    assert [line for line in lines if line.startswith("STEP")] == ["STEP 1:", "STEP 2:"]
    assert sum("Replace(Cord)" in line for line in lines) == 1  # "Final action taken: Replace(Cord)", not again
    assert [line for line in lines if line.startswith("reward so far")] == ["reward so far -1", "reward so far 9"]
    # the decision log is the paper's Fig. 8, belief replayed from the prior
    log = [line for line in lines if not line.startswith(("---", "reward so far")) and "solved in" not in line]
    assert "\n".join(log) == FIG8.read_text(encoding="utf-8").replace("\n\n", "\n").rstrip("\n")
    r = invoke("run", "--object", "wall_lamp", "--task", "troubleshooting", "--planner", "greedy", "--fault", "Lightbulb")
    steps = [line for line in r.output.splitlines() if line.startswith("STEP")]
    assert steps and len(steps) == len(set(steps)) and all("reward so far" in line for line in steps)


def test_run_with_a_crowd_model_from_a_basu2025_file(basu2025_dir: Path) -> None:
    """Line 3 of the file marks only the lightbulb (line 2 marks what the expert model marks):
    greedy on it replaces the lightbulb first and finds the cord late; on the expert model it
    replaces the cord first."""
    path = basu2025_dir / "troubleshooting" / "Troubleshooting Wall_planner_embeddings.txt"
    assert path.read_text().splitlines()[2] == "lightbulb,lightbulb"

    def run(*extra: str) -> dict:
        r = invoke("run", "--object", "wall_lamp", "--task", "troubleshooting", "--fault", "Cord", "--json", *extra)
        assert r.exit_code == 0, r.output
        return json.loads(r.output)

    crowd, expert = run("--causal-model", f"{path}:3"), run()
    actions = {name: [s["action"] for s in r["steps"]] for name, r in (("crowd", crowd), ("expert", expert))}
    assert expert["causal_model"]["name"] == "expert"
    assert actions["expert"] == ["Replace(Cord)"] and expert["reward"] == 10
    assert crowd["causal_model"]["name"].endswith(":3")
    assert actions["crowd"][0] == "Replace(Lightbulb)" and crowd["steps"][0]["info"]["belief"] == pytest.approx(0.9)
    # the cord is outside this model (belief 1 - α), so it comes only after the lightbulb
    assert crowd["n_steps"] > 1 and actions["crowd"][-1] == "Replace(Cord)"
    assert crowd["reward"] == 10 - (crowd["n_steps"] - 1) < expert["reward"]


def test_run_accepts_a_user_object_file(tmp_path: Path) -> None:
    from causalplan.objects.loader import _catalogue_file

    path = tmp_path / "lamp.yaml"
    path.write_text(_catalogue_file("wall_lamp").read_text().replace("name: wall_lamp", "name: my_lamp"))
    r = invoke("run", "--object", str(path), "--task", "assembly", "--planner", "oracle", "--json")
    assert r.exit_code == 0, r.output
    assert json.loads(r.output)["object"] == "my_lamp"


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["show", "lava_lamp"], "unknown object 'lava_lamp'"),
        (["run", "--object", "wall_lamp", "--task", "assembly", "--planner", "alphago"], "unknown planner 'alphago'"),
        (["run", "--object", "wall_lamp", "--task", "troubleshooting", "--fault", "Backplate"],
         "'Backplate' is not a fault location"),
        (["run", "--object", "wall_lamp", "--task", "assembly", "--causal-model", "nobody"],
         "no assembly causal model named 'nobody'"),
    ],
)
def test_errors_are_one_line_with_exit_status_2(args: list[str], message: str) -> None:
    proc = subprocess.run([sys.executable, "-m", "causalplan", *args], capture_output=True, text=True)
    assert proc.returncode == 2
    assert message in proc.stderr
    assert "Traceback" not in proc.stderr and len(proc.stderr.strip().splitlines()) == 1


def test_broken_object_file_error_names_file_and_entry(tmp_path: Path) -> None:
    path = tmp_path / "bad.yaml"
    path.write_text("name: bad\nfunction: x\nparts:\n  A: {function: a}\n  B: {function: b}\n"
                    "assembly:\n  connections: [[A, C]]\n  causal_model: [[A, B]]\n"
                    "troubleshooting:\n  problem: p\n  faults: [A]\n  causal_model: [A]\n")
    proc = subprocess.run([sys.executable, "-m", "causalplan", "show", str(path)], capture_output=True, text=True)
    assert proc.returncode == 2
    assert proc.stderr.strip() == f"error: {path}: assembly.connections[0]: unknown part 'C'; the parts are A, B"


def test_references_piped_shows_full_names() -> None:
    """Not a terminal (a pipe, CliRunner): the table keeps its full width, no name is cut short."""
    r = invoke("references")
    assert r.exit_code == 0, r.output
    assert "…" not in r.output
    for name in ("kerosene_lamp", "troubleshooting", "greedy+hcm", "max (Basu)", "greedy (Basu)", "random (Basu)"):
        assert name in r.output
    row = next(line for line in r.output.splitlines() if "wall_lamp" in line and "troubleshooting" in line)
    assert [c.strip() for c in row.strip("│ ").split("│")] == ["wall_lamp", "troubleshooting", "10", "9.00", "90.0", "5.50",
                                                              "55.0", "9", "8.00", "4.50"]


def test_run_reads_crowd_models_from_data_dir(basu2025_dir: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """``run --data-dir DIR`` is where ``crowd#K`` is read (the missing-data line tells a user to give it): an empty
    folder is that one line, exit 2; the authors' folder plays crowd#3 — whatever the environment says."""
    monkeypatch.setenv("CAUSALPLAN_BASU2025_DIR", str(tmp_path / "not-here"))
    args = ("run", "--object", "wall_lamp", "--task", "troubleshooting", "--fault", "Cord", "--causal-model", "crowd#3",
            "--json")
    empty = tmp_path / "empty"
    empty.mkdir()
    r = invoke(*args, "--data-dir", str(empty))
    assert r.exit_code == 2 and "Traceback" not in r.output
    (line,) = [line for line in r.output.splitlines() if line.strip()]
    assert str(empty) in line and "--data-dir" in line
    r = invoke(*args, "--data-dir", str(basu2025_dir))
    assert r.exit_code == 0, r.output
    assert json.loads(r.stdout)["causal_model"]["name"] == "crowd#3"
