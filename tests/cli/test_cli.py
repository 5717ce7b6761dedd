"""The command line: traces, JSON records, and one-line errors with exit status 2."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from causalplan.cli import app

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
    keys = {"object", "task", "planner", "fault", "seed", "steps", "actions", "reward", "reward_pct", "basu_reward"}
    assert keys <= set(records[0])
    assert sum(rec["reward"] for rec in records) / sum(rec["max_reward"] for rec in records) == pytest.approx(0.9)


def test_run_with_a_crowd_model_from_a_basu2025_file(basu2025_dir: Path) -> None:
    path = basu2025_dir / "troubleshooting" / "Troubleshooting Wall_planner_embeddings.txt"
    r = invoke("run", "--object", "wall_lamp", "--task", "troubleshooting", "--fault", "Cord",
               "--causal-model", f"{path}:2", "--json")
    assert r.exit_code == 0, r.output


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
