"""The local executor when a worker process dies mid-grid (kill -9, as the OOM killer does): the episodes
its pool held are played again in a new pool and the grid matches an uninterrupted run; with
``--episode-retries 0`` they are reported (exit 1) while the rest of the grid is played, and a rerun
plays exactly them."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
from experiment_helpers import first_difference, run_and_kill, snapshot, stored_count, write_config

from causalplan.experiments import Store, expand, load_config, run_experiment

psutil = pytest.importorskip("psutil")

#: POMCP episodes of a few tenths of a second: the grid is still running when a worker is killed.
PLANNERS = [{"name": "pomcp+hcm", "options": {"simulations": 500}}, {"name": "greedy"}]


def _grid(tmp_path: Path) -> Path:
    return write_config(tmp_path / "grid.yaml", name="local-faults", objects=["wall_lamp", "flashlight"],
                        tasks=["troubleshooting"], planners=PLANNERS, runs=2, seed=5)


def _cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "causalplan", "experiment", "run", *args]


def _cmdline(process: psutil.Process) -> str:
    """A child's command line, or "" for one that ended meanwhile (the runner's own short-lived children, e.g. the
    provenance's one-off commands while it plays an episode itself)."""
    try:
        return " ".join(process.cmdline())
    except psutil.NoSuchProcess:
        return ""


def _run_and_kill_a_worker(tmp_path: Path, store: Path, *extra: str) -> tuple[subprocess.CompletedProcess[str], int]:
    """Run the grid with 2 worker processes; once 2 episodes are stored, kill -9 one worker (each episode stored as
    it finishes, ``--db-flush-s 0``: the count stored is then how far the grid is, not how far its last write was)."""
    def victim(proc: subprocess.Popen[str]) -> psutil.Process | None:
        workers = [c for c in psutil.Process(proc.pid).children(recursive=True) if "spawn_main" in _cmdline(c)]
        return workers[0] if len(workers) >= 2 and store.exists() and stored_count(store) >= 2 else None

    return run_and_kill(_cli(str(_grid(tmp_path)), "--store", str(store), "--workers", "2", "--no-progress", "--db-flush-s", "0",
                                  *extra), victim)


@pytest.mark.slow
def test_a_killed_worker_is_replaced_and_the_grid_matches_an_uninterrupted_run(tmp_path: Path) -> None:
    """Before, the run stopped with exit 2 (BrokenProcessPool: "episode … failed")."""
    store = tmp_path / "killed.sqlite"
    proc, killed = _run_and_kill_a_worker(tmp_path, store)
    assert killed, f"no worker process was seen: {proc.stderr[-2000:]}"
    assert proc.returncode == 0, proc.stderr[-3000:]
    exp = load_config(_grid(tmp_path))
    total = len(expand(exp))
    assert f"{total} episodes played, 0 already stored" in proc.stdout, proc.stdout
    clean = tmp_path / "clean.sqlite"
    run_experiment(exp, clean, workers=1, progress=False)
    a, b = snapshot(store), snapshot(clean)
    assert a == b, first_difference(a, b)
    assert Store(store).leases() == []


@pytest.mark.slow
def test_without_retries_the_lost_episodes_are_reported_and_a_rerun_plays_exactly_them(tmp_path: Path) -> None:
    store = tmp_path / "killed.sqlite"
    proc, killed = _run_and_kill_a_worker(tmp_path, store, "--episode-retries", "0")
    assert killed
    assert proc.returncode == 1, proc.stderr[-3000:]
    failed = [line.split(": ")[1] for line in proc.stderr.splitlines() if line.startswith("failed: ")]
    assert failed and "BrokenProcessPool" in proc.stderr, proc.stderr[-3000:]
    assert "Traceback" not in proc.stderr
    exp = load_config(_grid(tmp_path))
    total = len(expand(exp))
    st = Store(store)
    assert st.count() == total - len(failed)  # the rest of the grid was played
    rerun = subprocess.run(_cli(str(_grid(tmp_path)), "--store", str(store), "--workers", "1", "--no-progress"),
                           capture_output=True, text=True, timeout=120)
    assert rerun.returncode == 0, rerun.stderr[-2000:]
    assert f"{len(failed)} episode" in rerun.stdout and f"{total - len(failed)} already stored" in rerun.stdout
    clean = tmp_path / "clean.sqlite"
    run_experiment(exp, clean, workers=1, progress=False)
    a, b = snapshot(store), snapshot(clean)
    assert a == b, first_difference(a, b)
