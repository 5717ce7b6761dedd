"""A lease's host is the host identity — host name, machine id, boot id and pid namespace
(:func:`causalplan.processes.host_id`) — not the host name alone. Runs whose machines or containers share a host
name judged each other's live leases dead by pid and took them (two runs in separate pid namespaces on one store
played 401 episodes for 220). Pids are now checked only when all of the identity matches, heartbeats otherwise;
shown here with processes in pid namespaces of their own (``unshare -p -f --mount-proc``), for the store's leases,
the run's start (dead leases dropped at once), whole runs, and the response cache's requests in flight."""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from experiment_helpers import write_config

from causalplan.experiments import Store, load_config
from causalplan.experiments.grid import expand
from causalplan.experiments.store import LeaseOwner
from causalplan.processes import HOST_ID_SEP, host_id, host_name, same_host

SRC = Path(__file__).resolve().parents[2] / "src"
WAIT_S = 300


def _unshare() -> list[str]:
    """The command prefix that runs a process in a new pid namespace, with its own /proc."""
    if shutil.which("unshare") is None:
        pytest.fail("unshare(1) (util-linux) is needed to test pid namespaces")
    return ["unshare", "-p", "-f", "--mount-proc"] if os.geteuid() == 0 else ["unshare", "-r", "-p", "-f", "--mount-proc"]


def _env() -> dict[str, str]:
    return {**os.environ, "PYTHONPATH": str(SRC)}


def test_the_host_identity() -> None:
    me = host_id()
    name, sep, digest = me.partition(HOST_ID_SEP)
    assert sep and re.fullmatch(r"[0-9a-f]{12}", digest), me
    assert same_host(me) and host_name(me) == name
    assert not same_host(name)  # a host name alone (an older causalplan's lease) is trusted for no pid
    assert not same_host(f"{name}{HOST_ID_SEP}000000000000")  # the same name, another machine or namespace
    inner = subprocess.run([*_unshare(), sys.executable, "-c",
                            "import os; from causalplan.processes import host_id; print(host_id(), os.getpid())"],
                           capture_output=True, text=True, timeout=WAIT_S, env=_env())
    assert inner.returncode == 0, inner.stderr
    other, pid = inner.stdout.split()
    assert host_name(other) == name and other != me and not same_host(other)
    assert int(pid) < 10  # its own pids: the one it has is another process's here


#: A run in a pid namespace of its own: it claims KEYS (printing what it got), then holds its leases until told.
_HOLDER = """
import json, sys
from causalplan.experiments import Store, load_config
from causalplan.experiments.store import LeaseOwner
st = Store(sys.argv[1])
exp = load_config(sys.argv[2])
owner = LeaseOwner()
dropped = st.drop_dead_leases(exp.name, owner)  # what a run does as it starts
got = st.claim(exp.name, json.loads(sys.argv[3]), owner, n=100, stale_after_s=60)
print(json.dumps({"id": owner.id, "pid": owner.pid, "dropped": dropped, "claimed": got.claimed, "busy": got.busy}),
      flush=True)
sys.stdin.readline()
"""


def test_leases_of_a_live_run_in_another_pid_namespace_are_not_taken(tmp_path: Path, store_url: str) -> None:
    exp = load_config(write_config(tmp_path / "c.yaml", name="ns", runs=1))
    keys = [s.key for s in expand(exp)][:6]
    st = Store(store_url)
    st.register(exp)
    outer = LeaseOwner()
    assert st.claim(exp.name, keys[3:], outer, n=3, stale_after_s=60).claimed == keys[3:]
    inner = subprocess.Popen([*_unshare(), sys.executable, "-c", _HOLDER, store_url, str(tmp_path / "c.yaml"),
                              json.dumps(keys)], stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                             text=True, env=_env())
    try:
        assert inner.stdout is not None and inner.stdin is not None
        line = inner.stdout.readline()
        assert line, inner.communicate(timeout=WAIT_S)[1]
        got = json.loads(line)
        # inside: this run's pids (outer.pid) mean nothing there — its leases are live by their heartbeats
        assert got["dropped"] == 0 and got["claimed"] == keys[:3] and got["busy"] == keys[3:], got
        assert got["pid"] < 10 and got["id"].startswith(host_name(outer.host))
        # outside: the inner run's pid (1 or 2) is a live process here, another one: not a reason to take its leases
        assert st.drop_dead_leases(exp.name, LeaseOwner()) == 0
        again = st.claim(exp.name, keys, LeaseOwner(), n=6, stale_after_s=60)
        assert again.claimed == [] and again.busy == keys, again
        held = {lease["episode_key"]: lease["owner"] for lease in st.leases(exp.name)}
        assert held == {**dict.fromkeys(keys[:3], got["id"]), **dict.fromkeys(keys[3:], outer.id)}
    finally:
        if inner.poll() is None:
            inner.communicate("\n", timeout=WAIT_S)
        st.close()


def test_a_dead_runs_leases_in_this_namespace_are_still_taken_at_once(tmp_path: Path) -> None:
    """The identity matches: the pid is checked, as before (a process of this namespace that is gone)."""
    store = str(tmp_path / "s.sqlite")
    exp = load_config(write_config(tmp_path / "c.yaml", name="ns", runs=1))
    keys = [s.key for s in expand(exp)][:3]
    Store(store).register(exp)
    script = ("import json, sys; from causalplan.experiments import Store; from causalplan.experiments.store import "
              "LeaseOwner; o = LeaseOwner(); Store(sys.argv[1]).claim('ns', json.loads(sys.argv[2]), o, n=3); print(o.id)")
    dead = subprocess.run([sys.executable, "-c", script, store, json.dumps(keys)], capture_output=True, text=True,
                          timeout=WAIT_S, env=_env())
    assert dead.returncode == 0, dead.stderr
    st = Store(store)
    assert {lease["owner"] for lease in st.leases("ns")} == {dead.stdout.strip()}
    assert st.drop_dead_leases("ns", LeaseOwner()) == 3 and st.leases("ns") == []


def test_two_runs_in_separate_pid_namespaces_play_each_episode_once(tmp_path: Path) -> None:
    """Two whole runs on one store, one of them in a pid namespace of its own, started together: between them
    they play the grid once (before, each took the other's live leases by pid and played them again)."""
    config = write_config(tmp_path / "c.yaml", name="pair", objects=["wall_lamp", "flashlight", "desk_lamp"], runs=3)
    store = str(tmp_path / "s.sqlite")
    total = len(expand(load_config(config)))
    run = [sys.executable, "-m", "causalplan", "experiment", "run", str(config), "--store", store, "--workers", "1",
           "--no-progress"]
    procs = [subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=_env())
             for cmd in (run, [*_unshare(), *run])]
    outs = [p.communicate(timeout=WAIT_S) for p in procs]
    assert [p.returncode for p in procs] == [0, 0], outs
    played = [int(re.search(r"(\d+) episodes? played", out).group(1)) for out, _ in outs]  # type: ignore[union-attr]
    assert sum(played) == total, (played, total, outs)
    st = Store(store)
    assert st.count("pair") == total and st.leases("pair") == []


def test_a_request_in_flight_from_another_pid_namespace_is_waited_for(tmp_path: Path) -> None:
    """The response cache's requests in flight: a sender in another pid namespace is not taken for dead by its pid."""
    from causalplan.llm.cache import ResponseCache

    path = tmp_path / "c.sqlite"
    ResponseCache(path).close()
    script = ("import sys; from causalplan.llm.cache import ResponseCache; c = ResponseCache(sys.argv[1]); "
              "print(c.lead('k'), flush=True); sys.stdin.readline()")
    sender = subprocess.Popen([*_unshare(), sys.executable, "-c", script, str(path)], stdin=subprocess.PIPE,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=_env())
    try:
        assert sender.stdout is not None
        assert sender.stdout.readline().strip() == "True", sender.communicate(timeout=WAIT_S)[1]
        cache = ResponseCache(path)
        assert cache._flying("k"), "a live sender in another pid namespace was taken for dead"
        assert not cache.lead("k")
        cache.close()
    finally:
        if sender.poll() is None:
            sender.communicate("\n", timeout=WAIT_S)
