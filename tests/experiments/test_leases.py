"""Leases of dead runs are taken over, and lease ages are measured on the database's clock.

A lease whose owner ran on this host and is gone (its pid is free, a zombie, or now another process) is
taken over at once by the next run, wherever its episode is in the grid and whether or not that episode
was stored (such a lease once stayed through 9 resumes). A lease's age is the database's clock
minus its heartbeat, so a host whose clock is off neither steals a live lease nor keeps a dead one.
Both databases (the ``store_url`` fixture).
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest
import sqlalchemy as sa
from experiment_helpers import write_config

from causalplan.experiments import Store, load_config, run_experiment
from causalplan.experiments.grid import expand
from causalplan.experiments.store import LEASES, LeaseOwner


def _exited_pid() -> int:
    """The pid of a process that ran on this host and has exited (and was reaped)."""
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait(timeout=60)
    return proc.pid


def _config(tmp_path: Path) -> Path:
    return write_config(tmp_path / "c.yaml", objects=["wall_lamp", "flashlight"], runs=2)


def test_a_dead_runs_leases_on_this_host_are_taken_over_at_once(tmp_path: Path, store_url: str) -> None:
    exp = load_config(_config(tmp_path))
    keys = [s.key for s in expand(exp)]
    st = Store(store_url)
    st.register(exp)
    run_experiment(exp, st, workers=1, progress=False, limit=2)  # the first two episodes are stored
    dead = LeaseOwner(pid=_exited_pid())
    # the dead run held a lease on an episode it stored (killed before its next claim released it)
    # and one on the grid's last episode
    stored = sorted(st.finished_keys(exp.name))[0]
    with st.engine.begin() as conn:
        now = st.db_now(conn)
        conn.execute(sa.insert(LEASES), [
            {"experiment_id": exp.name, "episode_key": key, "owner": dead.id, "pid": dead.pid, "host": dead.host,
             "claimed_at": now, "heartbeat_at": now} for key in (stored, keys[-1])
        ])
    assert len(st.leases(exp.name)) == 2
    seen: list[list[dict[str, Any]]] = []
    # a resume that plays one episode: its claims never reach the last key
    run_experiment(exp, st, workers=1, progress=False, limit=1, on_record=lambda spec, record: seen.append(st.leases(exp.name)))
    assert seen and all(lease["owner"] != dead.id for lease in seen[0]), "the dead run's leases outlived the next run's start"
    assert st.leases(exp.name) == []
    # the episode of the dead lease is free: a resume plays it
    rest = run_experiment(exp, st, workers=1, progress=False)
    assert rest.played + rest.skipped == len(keys) and st.count(exp.name) == len(keys)


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="tells zombies and reused pids apart through /proc")
def test_a_zombie_or_a_reused_pid_is_a_dead_owner(tmp_path: Path, store_url: str) -> None:
    exp = load_config(_config(tmp_path))
    keys = [s.key for s in expand(exp)]
    st = Store(store_url)
    st.register(exp)
    zombie = subprocess.Popen([sys.executable, "-c", "pass"])
    try:
        deadline = time.monotonic() + 60
        while Path(f"/proc/{zombie.pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z":
            assert time.monotonic() < deadline, "the child did not exit"
            time.sleep(0.01)
        # killed and not yet reaped by its parent: kill(pid, 0) still succeeds
        os.kill(zombie.pid, 0)
        st.claim(exp.name, keys[:1], LeaseOwner(pid=zombie.pid), n=1, stale_after_s=60)
        # this test's own pid, as a run that started before this process (another start time) would name it
        st.claim(exp.name, keys[1:2], LeaseOwner(pid=os.getpid(), token="0123456789ab.1"), n=1, stale_after_s=60)
        alive = LeaseOwner(pid=os.getpid())  # a live owner: another run in this very process
        st.claim(exp.name, keys[2:3], alive, n=1, stale_after_s=60)
        me = LeaseOwner()
        got = st.claim(exp.name, keys[:3], me, n=3, stale_after_s=60)
        assert got.claimed == keys[:2] and got.busy == keys[2:3]
    finally:
        zombie.wait(timeout=60)


def _backdate(st: Store, owner: LeaseOwner, seconds: float) -> None:
    """Set ``owner``'s heartbeats ``seconds`` before the database's clock, as if its host's clock were behind."""
    with st.engine.begin() as conn:
        now = st.db_now(conn)
        conn.execute(sa.update(LEASES).where(LEASES.c.owner == owner.id).values(heartbeat_at=now - seconds))


def test_lease_ages_are_on_the_databases_clock(tmp_path: Path, store_url: str, monkeypatch: pytest.MonkeyPatch) -> None:
    exp = load_config(_config(tmp_path))
    keys = [s.key for s in expand(exp)]
    st = Store(store_url)
    st.register(exp)
    elsewhere = LeaseOwner(host="other-host", pid=1)
    st.claim(exp.name, keys[:2], elsewhere, n=2, stale_after_s=60)
    _backdate(st, elsewhere, 10)  # it beat 10 s ago by the database's clock
    real = time.time
    monkeypatch.setattr(time, "time", lambda: real() + 3600)  # this host's clock runs an hour ahead
    me = LeaseOwner()
    got = st.claim(exp.name, keys[:2], me, n=2, stale_after_s=60)
    assert got.busy == keys[:2] and got.claimed == [], "a host whose clock is ahead took over a live lease"
    monkeypatch.setattr(time, "time", lambda: real() - 3600)  # and one whose clock is behind
    _backdate(st, elsewhere, 120)  # the other host stopped beating two minutes ago
    got = st.claim(exp.name, keys[:2], me, n=2, stale_after_s=60)
    assert got.claimed == keys[:2], "a host whose clock is behind kept a dead lease"
    # a heartbeat is the database's time too, whatever this host's clock says
    assert st.heartbeat(me) == 2
    with st.engine.connect() as conn:
        now = st.db_now(conn)
    assert all(abs(lease["heartbeat_at"] - now) < 600 for lease in st.leases(exp.name))


def test_the_stale_time_is_the_stores_option(tmp_path: Path, store_url: str) -> None:
    from causalplan.experiments.store import StoreOptions

    exp = load_config(_config(tmp_path))
    keys = [s.key for s in expand(exp)]
    st = Store(store_url, options=StoreOptions(lease_stale_s=5))
    st.register(exp)
    elsewhere = LeaseOwner(host="other-host", pid=1)
    st.claim(exp.name, keys[:1], elsewhere, n=1)
    _backdate(st, elsewhere, 10)
    assert st.claim(exp.name, keys[:1], LeaseOwner(), n=1).claimed == keys[:1]  # 10 s > 5 s: stale
    st.claim(exp.name, keys[1:2], elsewhere, n=1)
    _backdate(st, elsewhere, 10)
    assert Store(store_url).claim(exp.name, keys[1:2], LeaseOwner(), n=1).busy == keys[1:2]  # default 60 s: live
