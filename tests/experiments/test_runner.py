"""Killing a run mid-grid and rerunning it gives exactly the store of an uninterrupted run."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from experiment_helpers import first_difference, snapshot, write_config
from experiment_helpers import stored_count as _count

from causalplan.experiments import load_config, run_experiment
from causalplan.objects import CATALOGUE


def _cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "causalplan", "experiment", "run", *args]


def test_killed_run_resumes_to_the_uninterrupted_store(tmp_path: Path, store_url: str) -> None:
    config = write_config(tmp_path / "big.yaml", objects=list(CATALOGUE), runs=4, seed=5)
    total = len(load_config(config).planners) * 4 * (7 + sum(len(f) for f in load_config(config).faults.values()))
    killed = store_url  # a SQLite file or a PostgreSQL database
    proc = subprocess.Popen(
        _cli(str(config), "--store", str(killed), "--workers", "2", "--no-progress"),
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True,
    )
    try:
        deadline = time.monotonic() + 120
        while _count(killed) < 150:
            assert proc.poll() is None, proc.stderr.read().decode() if proc.stderr else ""
            assert time.monotonic() < deadline, "no episodes stored within 2 minutes"
            time.sleep(0.02)
        os.killpg(proc.pid, signal.SIGKILL)  # the runner and its worker processes, mid-grid
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout=30)
    assert proc.returncode == -signal.SIGKILL
    stored = _count(killed)
    assert 150 <= stored < total, f"the run was not interrupted mid-grid ({stored} of {total})"

    resumed = subprocess.run(_cli(str(config), "--store", str(killed), "--no-progress"), capture_output=True,
                             text=True, timeout=120)
    assert resumed.returncode == 0, resumed.stderr
    assert f"{total - stored} episodes played, {stored} already stored, {total} in the grid" in resumed.stdout

    clean = tmp_path / "clean.sqlite"
    run_experiment(load_config(config), clean, workers=1, progress=False)
    a, b = snapshot(killed), snapshot(clean)
    assert len(a) == len(b) == total
    assert a == b, first_difference(a, b)


def test_limit_and_summary(tmp_path: Path) -> None:
    exp = load_config(write_config(tmp_path / "c.yaml"))
    first = run_experiment(exp, tmp_path / "s.sqlite", workers=1, progress=False, limit=5)
    assert (first.played, first.skipped) == (5, 0)
    rest = run_experiment(exp, tmp_path / "s.sqlite", workers=1, progress=False)
    assert rest.played == first.total - 5 and rest.skipped == 5
    assert rest.by_planner["oracle"] > 0 and rest.tokens == 0


@pytest.mark.parametrize("terminal", [True, False])
def test_progress_reports_done_total_eta_and_tokens(tmp_path: Path, terminal: bool) -> None:
    from io import StringIO

    from rich.console import Console

    buf = StringIO()
    console = Console(file=buf, force_terminal=terminal, width=160)
    exp = load_config(write_config(tmp_path / "c.yaml", runs=1))
    run_experiment(exp, tmp_path / "s.sqlite", workers=2, progress=True, console=console)
    out = buf.getvalue()
    plain = re.sub(r"\x1b\[[0-9;?]*[A-Za-z]", "", out)
    assert "44/44 episodes" in plain and "no LLM" in plain and "ETA" in plain
    assert ("\x1b[" in out) is terminal  # a live bar on a terminal, plain lines in a log
