"""Several runs of one experiment on one store: safe starts, shared work, no episode played twice.

Each test runs against SQLite and PostgreSQL (the ``store_url`` fixture: a file, or a fresh database of
the test server).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from experiment_helpers import stored_count, write_config

from causalplan.experiments import Store, load_config, run_experiment
from causalplan.objects import CATALOGUE

#: One runner: load the config, wait for the common start time, run, log each episode it played.
RUNNER = """
import json, os, sys, time
from causalplan.experiments import load_config, run_experiment
if __name__ == "__main__":  # worker processes import this file too
    config, store, log, start, workers = sys.argv[1:6]
    exp = load_config(config)
    while time.time() < float(start):
        time.sleep(0.001)
    with open(log, "a", encoding="utf-8") as f:
        def played(spec, record):
            f.write(f"{os.getpid()} {spec.key}\\n")
            f.flush()
        s = run_experiment(exp, store, workers=int(workers), progress=False, on_record=played)
    print(json.dumps({"played": s.played, "by_others": getattr(s, "by_others", 0), "skipped": s.skipped, "total": s.total}))
"""


#: Bound on each wait for a runner (seconds): it tells a hang from a slow machine, never a speed.
WAIT_S = 120


def _start(tmp_path: Path, config: Path, store: str, n: int, *, workers: int = 1, delay: float = 6.0):
    script = tmp_path / "runner.py"
    script.write_text(RUNNER, encoding="utf-8")
    start = time.time() + delay  # after every interpreter has started and loaded the config
    return [
        subprocess.Popen(
            [sys.executable, str(script), str(config), str(store), str(tmp_path / f"log{i}.txt"), str(start), str(workers)],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        )
        for i in range(n)
    ]


def _plays(tmp_path: Path, i: int) -> list[str]:
    path = tmp_path / f"log{i}.txt"
    return [line.split(" ", 1)[1] for line in path.read_text().splitlines()] if path.exists() else []


def _big_grid(tmp_path: Path, file: str = "big.yaml", **fields: object) -> Path:
    return write_config(tmp_path / file, **{"objects": list(CATALOGUE), "runs": 3, "seed": 21, **fields})


def _communicate(procs: list[subprocess.Popen[str]]) -> list[tuple[str, str]]:
    try:
        return [p.communicate(timeout=WAIT_S) for p in procs]
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.wait(timeout=30)


def test_runs_started_together_share_the_grid_and_play_each_episode_once(tmp_path: Path, store_url: str) -> None:
    config, store = _big_grid(tmp_path), store_url  # a fresh store: all three migrate it
    procs = _start(tmp_path, config, store, 3)
    outs = _communicate(procs)
    for p, (_, err) in zip(procs, outs, strict=True):
        assert p.returncode == 0, err
        assert "Traceback" not in err, err
    summaries = [json.loads(out.strip().splitlines()[-1]) for out, _ in outs]
    total = summaries[0]["total"]
    plays = [_plays(tmp_path, i) for i in range(3)]
    every = [k for p in plays for k in p]
    assert len(every) == len(set(every)), "an episode was played twice"
    assert sum(s["played"] for s in summaries) == len(every) == total == stored_count(store)
    assert sum(1 for p in plays if p) >= 2, f"one run played the whole grid: {[len(p) for p in plays]}"
    assert all(s["played"] + s["by_others"] + s["skipped"] == total for s in summaries)
    assert Store(store).leases() == []

    # a second experiment on the migrated store, two runs: registration races, and the work is shared again
    other = _big_grid(tmp_path, "other.yaml", name="other", runs=2)
    for i in range(3):
        (tmp_path / f"log{i}.txt").unlink(missing_ok=True)
    procs = _start(tmp_path, other, store, 2)
    outs = _communicate(procs)
    assert [p.returncode for p in procs] == [0] * 2, [err for _, err in outs]
    plays = [_plays(tmp_path, i) for i in range(2)]
    every = [k for p in plays for k in p]
    assert len(every) == len(set(every)) == Store(store).count("other") == len(load_config(other).planners) * 2 * 65
    assert all(plays), f"one run played the whole grid: {[len(p) for p in plays]}"


def test_a_killed_runners_episodes_are_finished_by_the_other(tmp_path: Path, store_url: str) -> None:
    config, store = _big_grid(tmp_path, runs=6), store_url
    total = 4 * 6 * 65
    victim, survivor = _start(tmp_path, config, store, 2, workers=2, delay=2.0)
    try:
        deadline = time.monotonic() + WAIT_S
        while len(_plays(tmp_path, 0)) < 100:  # the victim has stored some of its episodes
            assert victim.poll() is None, victim.communicate()[1]
            assert time.monotonic() < deadline, f"the first runner stored nothing within {WAIT_S} s"
            time.sleep(0.02)
        os.kill(victim.pid, signal.SIGKILL)  # it holds leases on the episodes it is playing
        victim.wait(timeout=30)
        at_kill = stored_count(store)
        out, err = survivor.communicate(timeout=WAIT_S)
    finally:
        for p in (victim, survivor):
            if p.poll() is None:
                p.kill()
                p.wait(timeout=30)
    assert survivor.returncode == 0, err
    assert at_kill < total, "the grid was finished before the kill"
    by_victim, by_survivor = set(_plays(tmp_path, 0)), _plays(tmp_path, 1)
    assert len(by_survivor) == len(set(by_survivor)) and not by_victim & set(by_survivor), "an episode was played twice"
    assert stored_count(store) == total  # the survivor took over the dead runner's leases
    assert Store(store).leases() == []
    summary = json.loads(out.strip().splitlines()[-1])
    assert summary["played"] == len(by_survivor) > 0
    rerun = run_experiment(load_config(config), store, workers=1, progress=False)
    assert (rerun.played, rerun.skipped) == (0, total)


def test_stale_leases_are_claimed_again_and_live_ones_are_not(tmp_path: Path, store_url: str) -> None:
    from causalplan.experiments.store import LeaseOwner

    exp = load_config(write_config(tmp_path / "c.yaml", runs=1, objects=["wall_lamp"]))
    st = Store(store_url)
    st.register(exp)
    keys = [f"k{i}" for i in range(6)]
    me, alive_elsewhere, dead_here = LeaseOwner(), LeaseOwner(host="other-host", pid=1), LeaseOwner(pid=2**22 + 12345)
    assert st.claim("t", keys[:2], alive_elsewhere, n=2, stale_after_s=60).claimed == keys[:2]
    assert st.claim("t", keys[2:4], dead_here, n=2, stale_after_s=60).claimed == keys[2:4]
    got = st.claim("t", keys, me, n=10, stale_after_s=60)
    assert got.busy == keys[:2] and got.claimed == keys[2:]  # the dead owner's leases, and the free keys
    # another host's lease is stale once its heartbeat is older than the timeout
    assert st.claim("t", keys[:2], me, n=2, stale_after_s=0.0).claimed == keys[:2]
    assert {lease["owner"] for lease in st.leases("t")} == {me.id}
    assert st.heartbeat(me) == 6
    st.release("t", me)
    assert st.leases("t") == []


def test_runs_share_the_slow_episodes_of_a_mixed_grid(tmp_path: Path) -> None:
    # fast planners (about 1 ms an episode) beside a slow one: a run must not claim the slow episodes
    # with the fast ones' big batches (it would then play them all while the other waits)
    config = write_config(
        tmp_path / "mixed.yaml", objects=["wall_lamp", "desk_lamp", "flashlight"], tasks=["assembly"], runs=4, seed=3,
        planners=[{"name": "greedy"}, {"name": "random"}, {"name": "pomcp", "options": {"simulations": 30_000}}],
    )
    store = str(tmp_path / "mixed.sqlite")  # the claim batching is the subject: SQLite only
    Store(store).close()  # migrated before (racing migrations are the first test's subject)
    procs = _start(tmp_path, config, store, 2)
    outs = _communicate(procs)
    for p, (_, err) in zip(procs, outs, strict=True):
        assert p.returncode == 0, err
    plays = [_plays(tmp_path, i) for i in range(2)]
    every = [k for p in plays for k in p]
    total = 3 * 4 * 3
    assert len(every) == len(set(every)) == total == stored_count(store)
    slow = [[k for k in p if k.endswith("/pomcp")] for p in plays]
    assert all(len(s) >= 3 for s in slow), f"slow episodes played per run: {[len(s) for s in slow]} of 12"
