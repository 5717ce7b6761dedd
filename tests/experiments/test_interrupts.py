"""Ctrl-C (once, twice, while the workers start) and SIGTERM end `causalplan experiment run` cleanly.

The contract: exit 130 (143 for SIGTERM) promptly with one line on stderr and no traceback (the worker
processes ignore SIGINT: the runner decides), no worker process left, no lease left in the store, and the
stored episodes kept: a rerun plays the rest, and the store holds the full grid, each episode once.

These tests do not depend on how the suite was started. A background job of a non-interactive shell
(``pytest … &`` in a script, nohup, some CI runners) inherits SIGINT ignored, and so would the run under
test, which rightly keeps an ignored SIGINT ignored. So the run is started through a small launcher
(:data:`LAUNCHER`) that first sets SIGINT to Python's own handler (``signal.default_int_handler``, what an
interpreter started from a terminal has) and SIGTERM to its default, then runs ``python -m causalplan``;
each test checks in ``/proc/PID/status`` that the run does not ignore the signal it is sent, and that the
signal arrived mid-grid (the run was alive, and fewer episodes than the grid's were stored). A separate
test keeps the documented behaviour: a run started with SIGINT ignored stays so.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import pytest
from experiment_helpers import query_store, write_config

from causalplan.experiments import load_config
from causalplan.experiments.grid import expand

pytestmark = pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="walks /proc (Linux)")

#: Generous bounds: they only tell a hang from a slow machine (no assertion is on speed).
EXIT_TIMEOUT_S = 60
START_TIMEOUT_S = 120


def _config(tmp_path: Path) -> Path:
    # ~160 episodes: POMCP ones (a fraction of a second each, in numba) keep the workers busy for a few seconds
    return write_config(
        tmp_path / "sig.yaml", name="sig", objects=["bicycle", "toilet"], tasks=["troubleshooting"],
        planners=[{"name": "pomcp+hcm"}, {"name": "greedy"}, {"name": "random"}], simulations=1024, runs=2, seed=3,
    )


#: ``python -c LAUNCHER sigint ARGS…``: SIGINT set to Python's handler ("default") or ignored ("ignore"), SIGTERM
#: to its default, whatever this process inherited; then ``causalplan ARGS…`` as ``python -m causalplan`` runs it.
LAUNCHER = (
    "import runpy, signal, sys\n"
    "mode = sys.argv.pop(1)\n"
    "signal.signal(signal.SIGINT, signal.default_int_handler if mode == 'default' else signal.SIG_IGN)\n"
    "signal.signal(signal.SIGTERM, signal.SIG_DFL)\n"
    "sys.argv[0] = 'causalplan'\n"
    "runpy.run_module('causalplan', run_name='__main__', alter_sys=True)\n"
)


def _cli(config: Path, store: Path, sigint: str | None = None) -> list[str]:
    """The run's command line; with ``sigint`` ("default" or "ignore") started through :data:`LAUNCHER`."""
    args = ["experiment", "run", str(config), "--store", str(store), "--workers", "2", "--no-progress"]
    if sigint is None:
        return [sys.executable, "-m", "causalplan", *args]
    return [sys.executable, "-c", LAUNCHER, sigint, *args]


def _ignores(pid: int, signum: int) -> bool:
    """Whether process ``pid`` ignores ``signum`` (the SigIgn mask of /proc/PID/status)."""
    status = (Path("/proc") / str(pid) / "status").read_text()
    mask = int(next(line.split()[1] for line in status.splitlines() if line.startswith("SigIgn:")), 16)
    return bool(mask >> (signum - 1) & 1)


def _stat(pid: int) -> list[str] | None:
    """The fields of /proc/PID/stat after the command name (state, ppid, pgrp, session, …); None if gone."""
    try:
        return (Path("/proc") / str(pid) / "stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return None


def _live(fields: list[str] | None) -> bool:
    return fields is not None and fields[0] not in ("Z", "X")


def _children(pid: int) -> set[int]:
    out = set()
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit() and _live(fields := _stat(int(entry.name))) and fields is not None and int(fields[1]) == pid:
            out.add(int(entry.name))
    return out


def _in_session(sid: int) -> set[int]:
    """Live processes of session ``sid`` (the runner's, started with a new session): its workers and tracker."""
    out = set()
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit() and _live(fields := _stat(int(entry.name))) and fields is not None and int(fields[3]) == sid:
            out.add(int(entry.name))
    return out


def _threads(pid: int) -> int:
    try:
        status = (Path("/proc") / str(pid) / "status").read_text()
    except OSError:
        return 0
    return int(next(line.split()[1] for line in status.splitlines() if line.startswith("Threads:")))


def _is_tracker(pid: int) -> bool:
    try:
        return b"resource_tracker" in (Path("/proc") / str(pid) / "cmdline").read_bytes()
    except OSError:
        return False


def _workers(pid: int) -> set[int]:
    return {c for c in _children(pid) if not _is_tracker(c)}


def _stored(store: Path) -> int:
    return query_store(store, "SELECT count(*) FROM episodes")


def _wait_for(proc: subprocess.Popen[bytes], err: Path, ready: Callable[[], bool], what: str) -> None:
    deadline = time.monotonic() + START_TIMEOUT_S
    while not ready():
        assert proc.poll() is None, f"the run ended before {what}: {err.read_text()}"
        assert time.monotonic() < deadline, f"no {what} within {START_TIMEOUT_S} s"
        time.sleep(0.02)


def _mid_run(proc: subprocess.Popen[bytes], store: Path) -> Callable[[], bool]:
    """Both workers past their initializer (they run the watchdog thread) and episodes stored: the grid is under way."""
    def ready() -> bool:
        workers = _workers(proc.pid)
        return len(workers) >= 2 and all(_threads(w) >= 2 for w in workers) and _stored(store) >= 40
    return ready


Ready = Callable[[subprocess.Popen[bytes], Path], Callable[[], bool]]  # (run, store) → "send the signal now?"


def _interrupt(
    tmp_path: Path, send: Callable[[subprocess.Popen[bytes]], None], ready: Ready, what: str,
    signum: int = signal.SIGINT, sigint: str = "default", exit_timeout_s: float = EXIT_TIMEOUT_S,
) -> tuple[int, list[str], Path, Path]:
    """Start a run (through :data:`LAUNCHER`: SIGINT handled, or ignored with ``sigint="ignore"``), wait for
    ``ready``, check that it does not ignore ``signum`` (unless told to) and that the grid is under way, ``send``
    it signals; its exit code and stderr lines once it has ended (killed after EXIT_TIMEOUT_S: a hang fails)."""
    config, store, err = _config(tmp_path), tmp_path / "s.sqlite", tmp_path / "stderr.txt"
    total = len(expand(load_config(config)))
    with err.open("wb") as err_file:
        proc = subprocess.Popen(_cli(config, store, sigint), stdout=subprocess.DEVNULL, stderr=err_file,
                                start_new_session=True)
    try:
        _wait_for(proc, err, ready(proc, store), what)
        assert _ignores(proc.pid, signum) is (sigint == "ignore" and signum == signal.SIGINT), (
            f"the run under test ignores signal {signum}: the launcher did not reset it")
        # the signal arrives mid-grid: the run is alive and has not stored the whole grid
        assert proc.poll() is None and _stored(store) < total, f"the grid ended before the signal ({_stored(store)} of {total})"
        send(proc)
        try:
            proc.wait(timeout=exit_timeout_s)
        except subprocess.TimeoutExpired:
            left = sorted(_in_session(proc.pid))
            pytest.fail(f"the run did not exit within {exit_timeout_s} s of the signal (processes {left}): "
                        f"{err.read_text()[-3000:]}")
        # the workers (and the resource tracker) end with the run: give them a moment, never a hang
        deadline = time.monotonic() + 10
        while (left := _in_session(proc.pid)) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert not left, f"processes of the run still alive after it exited: {sorted(left)}"
    finally:
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except (ProcessLookupError, PermissionError):
            pass
        proc.wait(timeout=30)
    assert proc.returncode is not None
    return proc.returncode, err.read_text().splitlines(), config, store


def _assert_resumes(config: Path, store: Path) -> None:
    """No lease left; a rerun plays exactly what is missing; the store then holds the full grid, each episode once."""
    assert query_store(store, "SELECT count(*) FROM episode_leases") == 0, "the interrupted run left leases in the store"
    stored = _stored(store)
    total = len(expand(load_config(config)))
    assert 0 <= stored < total, f"the run was not interrupted mid-grid ({stored} of {total})"
    rerun = subprocess.run(_cli(config, store), capture_output=True, text=True, timeout=120)
    assert rerun.returncode == 0, rerun.stderr
    assert f"{total - stored} episodes played, {stored} already stored, {total} in the grid" in rerun.stdout
    assert _stored(store) == total
    assert query_store(store, "SELECT count(DISTINCT episode_key) FROM episodes") == total
    assert query_store(store, "SELECT count(*) FROM episode_leases") == 0


def _assert_one_line(lines: list[str], prefix: str) -> None:
    text = "\n".join(lines)
    assert "Traceback" not in text, text
    assert "leaked" not in text, text
    assert len(lines) == 1 and lines[0].startswith(prefix), text


@pytest.mark.parametrize("gap_s", [0.05, 0.5])
def test_ctrl_c_twice_mid_run_exits_and_releases_everything(tmp_path: Path, gap_s: float) -> None:
    def twice(proc: subprocess.Popen[bytes]) -> None:  # a terminal's Ctrl-C: the whole process group, twice
        os.killpg(proc.pid, signal.SIGINT)
        time.sleep(gap_s)
        try:
            os.killpg(proc.pid, signal.SIGINT)
        except ProcessLookupError:  # already gone: fine
            pass

    rc, lines, config, store = _interrupt(tmp_path, twice, _mid_run, "episodes stored by two ready workers")
    assert rc == 130, lines
    _assert_one_line(lines, "interrupted: ")
    _assert_resumes(config, store)


def test_ctrl_c_while_the_workers_start(tmp_path: Path) -> None:
    def starting(proc: subprocess.Popen[bytes], store: Path) -> Callable[[], bool]:
        # a worker process started a moment ago: its interpreter is up (a Ctrl-C is a KeyboardInterrupt there)
        # and it is importing, before its initializer or just past it
        seen: list[float] = []

        def ready() -> bool:
            if not seen and _workers(proc.pid):
                seen.append(time.monotonic())
            return bool(seen) and time.monotonic() - seen[0] >= 0.15
        return ready

    rc, lines, config, store = _interrupt(tmp_path, lambda proc: os.killpg(proc.pid, signal.SIGINT), starting,
                                          "worker process starting")
    assert rc == 130, lines
    assert _stored(store) < len(expand(load_config(config))), "the run was not interrupted mid-grid"
    _assert_one_line(lines, "interrupted: ")
    assert query_store(store, "SELECT count(*) FROM episode_leases") == 0, "the interrupted run left leases in the store"


@pytest.mark.parametrize("target", ["runner", "group"])
def test_sigterm_is_handled_like_ctrl_c(tmp_path: Path, target: str) -> None:
    def term(proc: subprocess.Popen[bytes]) -> None:
        if target == "runner":
            os.kill(proc.pid, signal.SIGTERM)  # what a supervisor sends: the workers must be ended by the runner
        else:
            os.killpg(proc.pid, signal.SIGTERM)

    rc, lines, config, store = _interrupt(tmp_path, term, _mid_run, "episodes stored by two ready workers",
                                          signum=signal.SIGTERM)
    assert rc == 128 + signal.SIGTERM, lines
    _assert_one_line(lines, "terminated: ")
    _assert_resumes(config, store)


def test_a_run_started_with_sigint_ignored_keeps_it_ignored(tmp_path: Path) -> None:
    """docs/how-to/failure-behaviour.md: whoever starts a run with SIGINT ignored (nohup, a background job) keeps it
    so — a Ctrl-C to the run, sent mid-grid, changes nothing: the run plays the whole grid and exits 0."""
    def ctrl_c(proc: subprocess.Popen[bytes]) -> None:
        os.killpg(proc.pid, signal.SIGINT)

    rc, lines, config, store = _interrupt(tmp_path, ctrl_c, _mid_run, "episodes stored by two ready workers",
                                          sigint="ignore", exit_timeout_s=120)
    assert rc == 0, lines
    assert "Traceback" not in "\n".join(lines) and not any(line.startswith("interrupted") for line in lines), lines
    total = len(expand(load_config(config)))
    assert _stored(store) == total
    assert query_store(store, "SELECT count(*) FROM episode_leases") == 0


@pytest.mark.filterwarnings("ignore::pytest.PytestUnraisableExceptionWarning")  # ctypes reports what it drops
def test_a_ctrl_c_swallowed_by_a_ctypes_callback_is_raised_after_it() -> None:
    """numba's compiler calls Python from C through ctypes callbacks; a KeyboardInterrupt raised in one is printed and
    dropped by ctypes, so a Ctrl-C while the runner's process loaded an episode's kernels was lost (the run went on
    to the end, exit 0). :func:`surfaced_signals` raises it once the block ends; a handler that does not raise, or
    a block that raised the exception itself, are left as they are."""
    import ctypes

    from causalplan.experiments.executors import surfaced_signals

    callback = ctypes.CFUNCTYPE(None)(lambda: signal.raise_signal(signal.SIGINT))
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        callback()  # without the guard: the interrupt is dropped ("Exception ignored on calling ctypes callback")
        reported: list[object] = []
        hook, sys.unraisablehook = sys.unraisablehook, reported.append
        try:
            with pytest.raises(KeyboardInterrupt):
                with surfaced_signals():
                    callback()
        finally:
            sys.unraisablehook = hook
        assert reported == []  # ctypes's "Exception ignored …" of it is not printed: the run's own line says it stopped
        with pytest.raises(KeyboardInterrupt):  # raised by the block itself: once, not again after it
            with surfaced_signals():
                signal.raise_signal(signal.SIGINT)
        noted: list[int] = []
        signal.signal(signal.SIGINT, lambda signum, frame: noted.append(signum))
        with surfaced_signals():  # a handler that only notes the signal: nothing raised
            callback()
        assert noted == [signal.SIGINT]
        assert signal.getsignal(signal.SIGINT) is not signal.default_int_handler  # the handler is put back
    finally:
        signal.signal(signal.SIGINT, previous)
