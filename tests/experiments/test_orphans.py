"""Killing `causalplan experiment run` with SIGKILL leaves no worker (or resource tracker) behind."""

from __future__ import annotations

import os
import signal
import sqlite3
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from experiment_helpers import write_config

from causalplan.objects import CATALOGUE

pytestmark = pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="walks /proc (Linux)")


def _children(pid: int) -> set[int]:
    """Pids whose parent is ``pid`` (from /proc/*/stat)."""
    out = set()
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
        except OSError:
            continue
        fields = stat.rsplit(")", 1)[1].split()
        if int(fields[1]) == pid and fields[0] != "Z":
            out.add(int(entry.name))
    return out


def _stored(store: Path) -> int:
    if not store.exists():
        return 0
    try:
        con = sqlite3.connect(f"file:{store}?mode=ro", uri=True, timeout=5)
        try:
            return int(con.execute("SELECT count(*) FROM episodes").fetchone()[0])
        finally:
            con.close()
    except sqlite3.OperationalError:  # not created yet
        return 0


def _ready_worker(pid: int) -> bool:
    """A worker process past its initializer (it runs the parent watchdog thread: two threads or more)."""
    try:
        status = Path(f"/proc/{pid}/status").read_text()
        cmdline = Path(f"/proc/{pid}/cmdline").read_bytes()
    except OSError:
        return False
    threads = int(next(line.split()[1] for line in status.splitlines() if line.startswith("Threads:")))
    return b"resource_tracker" in cmdline or threads >= 2


def _alive(pid: int) -> bool:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


def test_workers_and_tracker_exit_when_the_runner_is_killed(tmp_path: Path) -> None:
    config = write_config(tmp_path / "long.yaml", objects=list(CATALOGUE), runs=200, seed=3)
    store = tmp_path / "s.sqlite"
    err = (tmp_path / "stderr.txt").open("wb")
    proc = subprocess.Popen(
        [sys.executable, "-m", "causalplan", "experiment", "run", str(config), "--store", str(store),
         "--workers", "2", "--no-progress"],
        stdout=subprocess.PIPE, stderr=err, start_new_session=True,
    )
    eof = threading.Event()

    def drain() -> None:  # like `… | cat`: EOF only when every holder of the pipe is gone
        assert proc.stdout is not None
        while proc.stdout.read(4096):
            pass
        eof.set()

    reader = threading.Thread(target=drain, daemon=True)
    reader.start()
    children: set[int] = set()
    try:
        deadline = time.monotonic() + 120
        # two workers past their initializer, the resource tracker, and episodes in the store
        while len(children := _children(proc.pid)) < 3 or not all(map(_ready_worker, children)) or _stored(store) < 20:
            assert proc.poll() is None, f"the run ended before it could be killed: {(tmp_path / 'stderr.txt').read_text()}"
            assert time.monotonic() < deadline, f"workers did not start within 2 minutes ({children})"
            time.sleep(0.05)
        time.sleep(0.5)
        children = _children(proc.pid)
        os.kill(proc.pid, signal.SIGKILL)  # only the runner: its children must notice on their own
        proc.wait(timeout=30)
        deadline = time.monotonic() + 5
        while any(_alive(c) for c in children) and time.monotonic() < deadline:
            time.sleep(0.05)
        left = {c for c in children if _alive(c)}
        assert not left, f"children of the killed runner still alive 5 s later: {sorted(left)}"
        assert eof.wait(5), "the runner's stdout is still held open"
    finally:
        err.close()
        for pid in [proc.pid, *children]:
            try:
                os.kill(pid, signal.SIGKILL)
            except (ProcessLookupError, PermissionError):
                pass


def test_the_portable_watchdog_alone_ends_an_orphaned_worker(tmp_path: Path) -> None:
    """Without the Linux death signal: a process running only the watchdog exits when its parent dies."""
    script = (
        "import multiprocessing as mp, os, sys, time\n"
        "from causalplan.experiments.executors import _watch_parent\n"
        "if __name__ == '__main__':\n"
        "    child = mp.get_context('spawn').Process(target=_watch_parent, args=(os.getpid(),))\n"
        "    child.start()\n"
        "    print(child.pid, flush=True)\n"
        "    time.sleep(600)\n"
    )
    (tmp_path / "parent.py").write_text(script, encoding="utf-8")
    proc = subprocess.Popen([sys.executable, str(tmp_path / "parent.py")], stdout=subprocess.PIPE, text=True)
    child = 0
    try:
        assert proc.stdout is not None
        child = int(proc.stdout.readline())
        time.sleep(0.5)
        assert _alive(child)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
        deadline = time.monotonic() + 5
        while _alive(child) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert not _alive(child), "the watchdog did not end the orphaned process"
    finally:
        for pid in (proc.pid, child):
            try:
                if pid:
                    os.kill(pid, signal.SIGKILL)
            except (ProcessLookupError, PermissionError):
                pass
