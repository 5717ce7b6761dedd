"""``causalplan status`` and the partial-grid banner: what a store says about a grid being played."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from experiment_helpers import write_config

from causalplan.experiments import Store, expand, load_config, run_experiment
from causalplan.experiments.progress import grid_size, store_status
from causalplan.experiments.store import LeaseOwner
from causalplan.experiments.store.failures import failures, record_failure
from causalplan.report import build_report

ROOT = Path(__file__).resolve().parents[2]


def _cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "causalplan", *args]


def _env() -> dict[str, str]:
    return {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT / "src"), os.environ.get("PYTHONPATH", "")])}


@pytest.mark.parametrize("fields", [
    {},
    {"faults": 2, "runs": 3},
    {"causal_model": ["expert", "none"], "planners": [{"name": "greedy"}, {"name": "random"}], "alpha": [0.5, 0.9]},
])
def test_grid_size_from_the_stored_config_is_the_grid(tmp_path: Path, fields: dict[str, object]) -> None:
    exp = load_config(write_config(tmp_path / "c.yaml", **fields))
    st = Store(tmp_path / "s.sqlite")
    stored = st.register(exp)
    assert grid_size(stored.config) == len(expand(exp))


def _partial(tmp_path: Path, played: int = 5) -> tuple[Path, int]:
    config = write_config(tmp_path / "c.yaml", name="grid")
    exp = load_config(config)
    run_experiment(exp, tmp_path / "s.sqlite", workers=1, progress=False, limit=played)
    return tmp_path / "s.sqlite", len(expand(exp))


def test_status_of_a_grid_being_played(tmp_path: Path) -> None:
    path, total = _partial(tmp_path)
    st = Store(path)
    todo = sorted(set(s.key for s in expand(load_config(tmp_path / "c.yaml"))) - st.finished_keys("grid"))
    live, dead = LeaseOwner(host="node-a", pid=os.getpid()), LeaseOwner(host="node-b", pid=4242)
    st.claim("grid", todo[:3], live, n=3, stale_after_s=60)
    st.claim("grid", todo[3:5], dead, n=2, stale_after_s=60)
    record_failure(st, "grid", todo[5], "WorkerCrashedError: the worker died (tried 3 times)", host="node-a", pid=7)
    now = time.time()
    [status] = store_status(st, now=now + 90, stale_after_s=60)  # 90 s later: every heartbeat is 90 s old
    assert (status.stored, status.total, status.complete) == (5, total, False)
    assert [(h.host, h.episodes, h.stale) for h in status.holders] == [("node-a", 3, True), ("node-b", 2, True)]
    assert all(85 <= h.heartbeat_age_s <= 200 for h in status.holders)
    assert sum(status.per_minute) == 5 and status.per_minute[-1] == 0  # stored more than a minute before "now"
    [fresh] = store_status(st, stale_after_s=60)
    assert sum(fresh.per_minute) == 5 and fresh.rate_per_min and fresh.eta_s and fresh.eta_s > 0
    assert not any(h.stale for h in fresh.holders)
    assert [(f.key, f.host) for f in fresh.failures] == [(todo[5], "node-a")]

    proc = subprocess.run(_cli("status", str(path)), capture_output=True, text=True, timeout=60, env=_env())
    assert proc.returncode == 0, proc.stderr
    out = proc.stdout
    assert f"experiment grid (config {load_config(tmp_path / 'c.yaml').config_hash}): 5 of {total} episodes; partial" in out
    assert "leases: 5 held by 2 runs:" in out and "node-a" in out and "node-b" in out
    assert "pid 4242: 2 episodes, heartbeat" in out
    assert "ETA" in out and "episodes/min over the last 5 min" in out
    assert f"failed: 1 episode not stored (a rerun plays them):\n    {todo[5]}: WorkerCrashedError" in out


def test_a_failure_goes_once_the_episode_is_stored(tmp_path: Path) -> None:
    path, _ = _partial(tmp_path, played=2)
    st = Store(path)
    key = sorted(st.finished_keys("grid"))[0]
    record_failure(st, "grid", key, "lost", host="h", pid=1)
    record_failure(st, "grid", "not/stored/yet", "lost", host="h", pid=1)
    record_failure(st, "grid", "not/stored/yet", "lost again", host="h", pid=2)  # the latest note replaces the first
    assert [(f["episode_key"], f["error"]) for f in failures(st, "grid")] == [("not/stored/yet", "lost again")]


def test_status_of_a_complete_grid_and_watch_stops_by_itself(tmp_path: Path) -> None:
    config = write_config(tmp_path / "c.yaml", name="done", runs=1, objects=["wall_lamp"])
    run_experiment(load_config(config), tmp_path / "s.sqlite", workers=1, progress=False)
    total = len(expand(load_config(config)))
    proc = subprocess.run(_cli("status", str(tmp_path / "s.sqlite"), "--watch", "--interval", "0.5"),
                          capture_output=True, text=True, timeout=60, env=_env())
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.count("store sqlite:///") == 1  # complete and no lease: one refresh is all
    assert f"{total} of {total} episodes (100 %)" in proc.stdout and "partial" not in proc.stdout
    assert "the grid is complete" in proc.stdout and "leases: 0 held by 0 runs" in proc.stdout


def test_watch_refreshes_and_ctrl_c_ends_it_quietly(tmp_path: Path) -> None:
    path, _ = _partial(tmp_path)
    counted = subprocess.run(_cli("status", str(path), "--watch", "--interval", "0.5", "--count", "2"),
                             capture_output=True, text=True, timeout=60, env=_env())
    assert counted.returncode == 0 and counted.stdout.count("; partial") == 2, counted.stderr
    # SIGINT at its default in the child whatever this process inherited (a background job ignores it)
    proc = subprocess.Popen(_cli("status", str(path), "--watch", "--interval", "0.5"), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=_env(),
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        assert proc.stdout is not None
        assert "; partial" in proc.stdout.readline() + proc.stdout.readline()  # it is watching
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130 and err == "", err


@pytest.mark.parametrize("args, message", [
    (["nowhere.sqlite"], "nowhere.sqlite: no such results store"),
    (["STORE", "--experiment", "other"], "has no experiment 'other' (grid)"),
])
def test_status_bad_input_is_one_line(tmp_path: Path, args: list[str], message: str) -> None:
    path, _ = _partial(tmp_path, played=1)
    args = [str(path) if a == "STORE" else str(tmp_path / a) if a.endswith(".sqlite") else a for a in args]
    proc = subprocess.run(_cli("status", *args), capture_output=True, text=True, timeout=60, env=_env())
    assert proc.returncode == 2 and proc.stderr.startswith("error: ") and message in proc.stderr, proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1


def test_a_report_of_a_partial_grid_says_so_at_the_top(tmp_path: Path) -> None:
    path, total = _partial(tmp_path, played=7)
    result = build_report(path, tmp_path / "out")
    md = (tmp_path / "out" / "report.md").read_text(encoding="utf-8").splitlines()
    assert md[2].startswith(f"7 of {total} episodes; partial.")
    html = result.html.read_text(encoding="utf-8")
    assert f"<strong>7 of {total} episodes; partial</strong>" in html
    run_experiment(load_config(tmp_path / "c.yaml"), path, workers=1, progress=False)
    build_report(path, tmp_path / "full")
    full = (tmp_path / "full" / "report.md").read_text(encoding="utf-8")
    assert f"{total} of {total} episodes." in full and "partial" not in full


def test_a_dead_runs_leases_on_this_host_are_shown_gone_and_no_eta_without_a_live_run(tmp_path: Path) -> None:
    """A run killed on this host leaves leases whose heartbeat is fresh: status says its process is gone (as the
    next run will take them at once), not "heartbeat 7 s ago" as if it played on, and with no live run there is no
    rate to foresee an end by: no ETA."""
    path, _ = _partial(tmp_path)
    st = Store(path)
    todo = sorted(set(s.key for s in expand(load_config(tmp_path / "c.yaml"))) - st.finished_keys("grid"))
    script = ("import json, sys; from causalplan.experiments import Store; from causalplan.experiments.store import "
              "LeaseOwner; o = LeaseOwner(); Store(sys.argv[1]).claim('grid', json.loads(sys.argv[2]), o, n=4); "
              "print(o.pid)")
    dead = subprocess.run([sys.executable, "-c", script, str(path), json.dumps(todo[:4])], capture_output=True,
                          text=True, timeout=60, env=_env())
    assert dead.returncode == 0, dead.stderr
    [status] = store_status(st, stale_after_s=60)
    [holder] = status.holders
    assert holder.gone and not holder.stale and not holder.alive and holder.heartbeat_age_s < 60
    assert not status.playing and status.eta_s is None
    proc = subprocess.run(_cli("status", str(path)), capture_output=True, text=True, timeout=60, env=_env())
    assert proc.returncode == 0, proc.stderr
    assert f"pid {dead.stdout.strip()}: 4 episodes, heartbeat" in proc.stdout
    assert "(its process is gone: its episodes go to another run)" in proc.stdout
    assert "rate: no run is playing the grid now (per minute, oldest first: " in proc.stdout
    assert "no ETA: rerun the command to resume" in proc.stdout and " ETA " not in proc.stdout.replace("no ETA", "")
    # a live run of this host (this very process): its leases are not gone, and an ETA is foreseen again
    st.claim("grid", todo[4:6], LeaseOwner(), n=2, stale_after_s=60)
    [status] = store_status(st, stale_after_s=60)
    assert status.playing and status.eta_s is not None and status.eta_s > 0
    st.close()


def test_watch_waits_for_an_experiment_not_registered_yet(tmp_path: Path) -> None:
    """`status --watch --experiment X` started before X's runs: it waits for X, saying so once, then watches it to
    the end (it was exit status 2, "no experiment X")."""
    path = tmp_path / "s.sqlite"
    Store(path).close()  # the store exists; the experiment is not in it yet
    config = write_config(tmp_path / "c.yaml", name="later", runs=1, objects=["wall_lamp"])
    proc = subprocess.Popen(_cli("status", str(path), "--watch", "--experiment", "later", "--interval", "0.5"),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=_env())
    try:
        assert proc.stdout is not None
        first = proc.stdout.readline()
        assert first.startswith(f"waiting for experiment later to appear in the store sqlite:///{path}"), first
        run_experiment(load_config(config), path, workers=1, progress=False)
        out, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err
    assert "waiting for experiment" not in out  # said once
    assert "experiment later" in out and "the grid is complete" in out


def test_a_run_that_cannot_start_its_executor_registers_nothing(tmp_path: Path) -> None:
    """A bad Ray address: the run fails before playing anything, and leaves no experiment at 0 % in the store
    (a `status --watch` on it never ended)."""
    pytest.importorskip("ray")
    config = write_config(tmp_path / "c.yaml", name="noray", runs=1, objects=["wall_lamp"])
    path = tmp_path / "s.sqlite"
    proc = subprocess.run(_cli("experiment", "run", str(config), "--store", str(path), "--executor", "ray",
                               "--ray-address", "127.0.0.1:1", "--no-progress"),
                          capture_output=True, text=True, timeout=120, env=_env())
    assert proc.returncode == 2 and "--ray-address 127.0.0.1:1: no Ray cluster answers there" in proc.stderr, proc.stderr
    st = Store(path)
    assert st.experiments() == []
    st.close()
    watch = subprocess.run(_cli("status", str(path), "--watch", "--interval", "0.5"),  # nothing to wait for: it ends
                           capture_output=True, text=True, timeout=60, env=_env())
    assert watch.returncode == 0 and watch.stdout.count("no experiment yet") == 1, watch.stdout + watch.stderr
