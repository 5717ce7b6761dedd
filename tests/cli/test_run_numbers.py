"""`run`'s numbers are checked like `assist`'s and a grid's: seeds up to 2^63 − 1 (every run's
seed, seed + i), at most 10^6 episodes; and `experiment run` refuses an in-memory SQLite store, which would
be thrown away at the end. Each is one line, exit 2, before any episode is played."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from typer.testing import CliRunner

from causalplan.cli import app
from causalplan.limits import MAX_INT
from cli_helpers import one_error

RUN = ["run", "--object", "wall_lamp", "--task", "troubleshooting"]


@pytest.mark.parametrize("args, fragment", [
    (["--seed", "9" * 30], "--seed"),
    (["--seed", str(MAX_INT + 1)], "--seed"),
    (["--seed", str(MAX_INT), "--runs", "2"], "the last run's seed passes"),
], ids=["seed-10^30", "seed-2^63", "last-seed-past-2^63-1"])
def test_run_seeds_past_the_limit_are_one_line(args: list[str], fragment: str) -> None:
    one_error(CliRunner().invoke(app, [*RUN, *args]), fragment)


@pytest.mark.parametrize("runs, fragment", [
    ("1000000000", "--runs"),
    ("400000", "1,200,000 episodes; at most 1,000,000"),  # 3 fault locations of the wall lamp
])
def test_run_counts_past_the_limit_are_one_line(runs: str, fragment: str) -> None:
    # a child process with a timeout: a run that is not refused would play 10^9 episodes
    proc = subprocess.run([sys.executable, "-m", "causalplan", *RUN, "--planner", "oracle", "--runs", runs, "--json"],
                          capture_output=True, text=True, timeout=120)
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2 and len(lines) == 1 and lines[0].startswith("error: ") and fragment in lines[0], proc.stderr
    assert proc.stdout == ""


def test_run_at_the_limits_still_plays() -> None:
    result = CliRunner().invoke(app, [*RUN, "--fault", "Cord", "--seed", str(MAX_INT), "--json"])
    assert result.exit_code == 0, result.stderr
    assert f'"seed":{MAX_INT}' in result.stdout.replace(" ", "")


@pytest.mark.parametrize("url", ["sqlite://", "sqlite:///:memory:", "sqlite+pysqlite://",
                                 "sqlite:///file:x?mode=memory&cache=shared&uri=true"])
def test_experiment_run_refuses_an_in_memory_store(tmp_path: Path, url: str) -> None:
    config = tmp_path / "c.yaml"
    config.write_text(yaml.safe_dump({"name": "c", "objects": ["wall_lamp"], "tasks": ["troubleshooting"], "runs": 1,
                                      "planners": [{"name": "greedy"}]}))
    result = CliRunner().invoke(app, ["experiment", "run", str(config), "--store", url, "--no-progress"])
    one_error(result, "in-memory store is lost when the run ends")
    assert "next:" not in result.stdout and "episodes played" not in result.stdout
