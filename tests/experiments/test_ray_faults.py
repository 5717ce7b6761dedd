"""The Ray executor against a real Ray instance and its faults: a bad address is one line, a worker killed
mid-grid is retried (same records as the local executor), an episode that still fails is reported while the
rest of the grid is played, and a rerun plays exactly the missing ones.

Every Ray instance here runs in private network and process namespaces (:mod:`ray_helpers`): it listens on
loopback only, and everything it started ends with the command."""

from __future__ import annotations

import socket
import subprocess
import threading
from pathlib import Path

import pytest
from experiment_helpers import first_difference, run_and_kill, snapshot, write_config
from ray_helpers import cli, env, free_port, private_network_prefix

from causalplan.errors import plural
from causalplan.experiments import Store, expand, load_config, run_experiment

pytest.importorskip("ray", reason="the Ray executor tests need ray (pip install 'causalplan[ray]')")
psutil = pytest.importorskip("psutil")

#: POMCP episodes long enough (a few tenths of a second) that a worker is killed while it plays one.
PLANNERS = [{"name": "pomcp+hcm", "options": {"simulations": 500}}, {"name": "greedy"}]


def _grid(tmp_path: Path) -> Path:
    return write_config(tmp_path / "grid.yaml", name="ray-faults", objects=["wall_lamp", "flashlight"],
                        tasks=["troubleshooting"], planners=PLANNERS, runs=2, seed=5)


def _one_error_line(proc: subprocess.CompletedProcess[str]) -> str:
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    assert proc.returncode == 2, proc.stderr[-2000:]
    assert len(lines) == 1 and lines[0].startswith("error: "), proc.stderr[-2000:]
    assert "Traceback" not in proc.stderr
    return lines[0]


@pytest.mark.parametrize("how", ["flag", "env"])
def test_an_address_nothing_answers_at_is_one_line(tmp_path: Path, how: str) -> None:
    """Before, ``ray.init`` waited for minutes (the test's timeout ends it)."""
    address = f"127.0.0.1:{free_port()}"
    args = ["experiment", "run", str(_grid(tmp_path)), "--store", str(tmp_path / "s.sqlite"), "--executor", "ray",
            "--no-progress", *(["--ray-address", address] if how == "flag" else [])]
    environment = {**env(), **({"RAY_ADDRESS": address} if how == "env" else {})}
    proc = subprocess.run(cli(*args), capture_output=True, text=True, timeout=90, env=environment)
    line = _one_error_line(proc)
    assert address in line and "no Ray cluster answers there" in line
    assert Store(tmp_path / "s.sqlite").count() == 0


@pytest.mark.slow
def test_an_address_that_answers_but_is_not_ray_is_one_line(tmp_path: Path) -> None:
    """A listener that never speaks (not a Ray head): ray.init would wait; the run gives up within its bound."""
    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen(8)
    accepted: list[socket.socket] = []
    stop = threading.Event()

    def accept() -> None:
        server.settimeout(0.5)
        while not stop.is_set():
            try:
                accepted.append(server.accept()[0])
            except OSError:
                continue

    thread = threading.Thread(target=accept, daemon=True)
    thread.start()
    address = f"127.0.0.1:{server.getsockname()[1]}"
    try:
        proc = subprocess.run(cli("experiment", "run", str(_grid(tmp_path)), "--store", str(tmp_path / "s.sqlite"),
                                  "--executor", "ray", "--ray-address", address, "--no-progress"),
                              capture_output=True, text=True, timeout=100, env=env())
    finally:
        stop.set()
        thread.join(5)
        for conn in accepted:
            conn.close()
        server.close()
    line = _one_error_line(proc)
    assert address in line


def test_ray_address_needs_the_ray_executor(tmp_path: Path) -> None:
    proc = subprocess.run(cli("experiment", "run", str(_grid(tmp_path)), "--store", str(tmp_path / "s.sqlite"),
                              "--ray-address", "127.0.0.1:6379"), capture_output=True, text=True, timeout=90, env=env())
    assert "--ray-address 127.0.0.1:6379: only with --executor ray" in _one_error_line(proc)


def _confined() -> tuple[str, ...]:
    prefix = private_network_prefix()
    if prefix is None:
        pytest.skip("no private network namespace can be made here (unshare -n, or -r -n): Ray would listen on "
                    "every interface")
    return prefix


def _play_registered_workers(root_pid: int) -> list[psutil.Process]:
    """The Ray workers of this run that play an episode: among the run's own descendants only (its private pid
    namespace re-parents them to the run), never another run's on the same machine."""
    found = []
    try:
        processes = psutil.Process(root_pid).children(recursive=True)
    except psutil.NoSuchProcess:
        return []
    for p in processes:
        try:
            cmdline = p.cmdline()
        except (psutil.NoSuchProcess, psutil.AccessDenied):
            continue
        if cmdline and cmdline[0].startswith("ray::_play_registered"):
            found.append(p)
    return found


def _run_and_kill_a_worker(tmp_path: Path, store: Path, *extra: str) -> tuple[subprocess.CompletedProcess[str], int]:
    """``experiment run --executor ray`` on a local Ray instance in private namespaces; once a worker
    plays an episode, it is killed (SIGKILL). Returns the run's outcome and the pid killed."""
    args = ["experiment", "run", str(_grid(tmp_path)), "--store", str(store), "--executor", "ray", "--no-progress",
            *extra]
    # a worker shows the title ray::_play_registered while it plays an episode (else ray::IDLE)
    return run_and_kill([*_confined(), *cli(*args)], lambda proc: next(iter(_play_registered_workers(proc.pid)), None), env())


@pytest.mark.slow
def test_a_killed_worker_is_retried_and_the_grid_matches_the_local_executor(tmp_path: Path) -> None:
    """Before, the driver exited 2 within seconds (WorkerCrashedError: tasks had max_retries=0)."""
    local = tmp_path / "local.sqlite"
    run_experiment(load_config(_grid(tmp_path)), local, workers=1, progress=False)
    ray_store = tmp_path / "ray.sqlite"
    proc, killed = _run_and_kill_a_worker(tmp_path, ray_store)
    assert killed, f"no Ray worker was seen playing an episode: {proc.stderr[-2000:]}"
    assert proc.returncode == 0, proc.stderr[-3000:]
    total = len(snapshot(local))
    # each episode stored once, by this run (a retried task's record is the one stored)
    assert f"{total} episodes played, 0 already stored" in proc.stdout, proc.stdout
    a, b = snapshot(ray_store), snapshot(local)
    assert a == b, first_difference(a, b)
    assert Store(ray_store).leases() == []


@pytest.mark.slow
def test_an_episode_that_still_fails_is_reported_and_a_rerun_plays_exactly_it(tmp_path: Path) -> None:
    store = tmp_path / "ray.sqlite"
    proc, killed = _run_and_kill_a_worker(tmp_path, store, "--episode-retries", "0")
    assert killed
    assert proc.returncode == 1, proc.stderr[-3000:]
    failed = [line.split(": ")[1] for line in proc.stderr.splitlines() if line.startswith("failed: ")]
    assert failed and "WorkerCrashedError" in proc.stderr, proc.stderr[-3000:]
    assert "rerun the same command to play them" in proc.stderr.splitlines()[-1]
    exp = load_config(_grid(tmp_path))
    st = Store(store)
    total = len(expand(exp))
    assert st.count() == total - len(failed)  # the rest of the grid was played
    assert not set(failed) & st.finished_keys(exp.name)
    status = subprocess.run(cli("status", str(store)), capture_output=True, text=True, timeout=60, env=env())
    assert status.returncode == 0, status.stderr
    assert f"{total - len(failed)} of {total} episodes; partial" in status.stdout
    assert all(key in status.stdout for key in failed) and "WorkerCrashedError" in status.stdout
    rerun = subprocess.run(cli("experiment", "run", str(_grid(tmp_path)), "--store", str(store), "--workers", "1",
                               "--no-progress"), capture_output=True, text=True, timeout=120, env=env())
    assert rerun.returncode == 0, rerun.stderr[-2000:]
    assert f"{plural(len(failed), 'episode')} played, {total - len(failed)} already stored" in rerun.stdout
    local = tmp_path / "local.sqlite"
    run_experiment(exp, local, workers=1, progress=False)
    a, b = snapshot(store), snapshot(local)
    assert a == b, first_difference(a, b)
    after = subprocess.run(cli("status", str(store)), capture_output=True, text=True, timeout=60, env=env())
    assert f"{total} of {total} episodes" in after.stdout and "partial" not in after.stdout
    assert "failed:" not in after.stdout  # stored since: no longer a failure


def test_episode_retries_is_checked_by_its_declaration(tmp_path: Path) -> None:
    proc = subprocess.run(cli("experiment", "run", str(_grid(tmp_path)), "--store", str(tmp_path / "s.sqlite"),
                              "--episode-retries", "-1"), capture_output=True, text=True, timeout=90, env=env())
    assert "--episode-retries: option episode_retries=-1: must be an integer between 0 and 100" in _one_error_line(proc)
