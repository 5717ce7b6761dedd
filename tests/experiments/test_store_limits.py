"""What a real study meets on its store: a full disk is one line naming the store and what is kept (and the store
stays consistent: a rerun with space completes it as if nothing happened); a store a newer causalplan wrote is
refused at open, before any episode is played; a store locked by another process, or a database that went
away, is said once — that the run waits, for what, until when — and once that it is back; error lines carry
no SQLAlchemy boilerplate, and a store's URL is masked one way in every line."""

from __future__ import annotations

import logging
import os
import shutil
import sqlite3
import subprocess
import sys
import threading
from pathlib import Path

import pytest
import sqlalchemy as sa
from experiment_helpers import first_difference, snapshot, write_config

from causalplan.experiments import Store, load_config, run_experiment
from causalplan.experiments.store import NewerStoreError, StoreFullError

SRC = Path(__file__).resolve().parents[2] / "src"
#: Bounds on waits (seconds): they tell a hang from a slow machine, never a speed.
WAIT_S = 300


def _cli(*args: str, env: dict[str, str] | None = None, timeout: float = WAIT_S) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "causalplan", *args], capture_output=True, text=True, timeout=timeout,
                          env={**os.environ, "PYTHONPATH": str(SRC), **(env or {})})


def _one_line(proc: subprocess.CompletedProcess[str], *fragments: str) -> str:
    assert proc.returncode == 2, (proc.stdout, proc.stderr)
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), proc.stderr
    for fragment in fragments:
        assert fragment in lines[0], lines[0]
    assert "Traceback" not in proc.stderr and "Background on this error" not in proc.stderr
    return lines[0]


# ----- a full disk ---------------------------------------------------------------------------------------------
def _limit_pages(st: Store, extra: int) -> None:
    """The SQLite store may grow by ``extra`` pages only: SQLite then says SQLITE_FULL, "database or disk is
    full", as it does when the disk is."""
    with st.engine.connect() as conn:
        pages = int(conn.exec_driver_sql("PRAGMA page_count").scalar_one())
    st.engine.dispose()
    sa.event.listen(st.engine, "connect", lambda dbapi, _: dbapi.execute(f"PRAGMA max_page_count={pages + extra}"))


def test_a_full_store_is_one_error_and_keeps_what_it_stored(tmp_path: Path) -> None:
    config = write_config(tmp_path / "c.yaml", name="full", runs=3)
    st = Store(tmp_path / "s.sqlite")
    _limit_pages(st, 12)
    with pytest.raises(StoreFullError) as err:
        run_experiment(load_config(config), st, workers=1, progress=False)
    message = str(err.value)
    assert message.startswith(f"the results store sqlite:///{tmp_path}/s.sqlite is full (database or disk is full)")
    assert "everything stored before is kept" in message and "rerun the same command" in message
    stored = st.count("full")
    st.close()
    with sqlite3.connect(tmp_path / "s.sqlite") as db:
        assert db.execute("PRAGMA integrity_check").fetchone() == ("ok",)
        assert db.execute("SELECT count(*) FROM episodes").fetchone() == (stored,)
    assert 0 < stored, "the store filled before any episode: the test shows nothing"
    # space again: the rerun plays what is missing, and the store equals a run that never stopped
    summary = run_experiment(load_config(config), tmp_path / "s.sqlite", workers=1, progress=False)
    assert summary.skipped == stored and summary.played == summary.total - stored > 0
    run_experiment(load_config(config), tmp_path / "clean.sqlite", workers=1, progress=False)
    a, b = snapshot(tmp_path / "s.sqlite"), snapshot(tmp_path / "clean.sqlite")
    assert a == b, first_difference(a, b)


def test_a_full_disk_from_the_command_line_is_one_line(tmp_path: Path) -> None:
    """A real full disk: a 1 MiB tmpfs, mounted in a private mount namespace (gone with the process)."""
    if os.geteuid() != 0 or shutil.which("unshare") is None:
        pytest.skip("a private tmpfs needs root and unshare(1); the page-limit test above covers the same error")
    config = write_config(tmp_path / "c.yaml", name="disk", objects=["wall_lamp", "flashlight", "bicycle"], runs=3)
    disk = tmp_path / "disk"
    disk.mkdir()
    script = (f"mount -t tmpfs -o size=1m tmpfs {disk} && {sys.executable} -m causalplan experiment run {config} "
              f"--store {disk}/s.sqlite --workers 1 --no-progress; echo rc=$? >&2; "
              f"{sys.executable} -c \"import sqlite3; db = sqlite3.connect('{disk}/s.sqlite'); "
              "print('integrity', db.execute('PRAGMA integrity_check').fetchone()[0], "
              "db.execute('SELECT count(*) FROM episodes').fetchone()[0])\"")
    proc = subprocess.run(["unshare", "-m", "sh", "-c", script], capture_output=True, text=True, timeout=WAIT_S,
                          env={**os.environ, "PYTHONPATH": str(SRC)})
    lines = [line for line in proc.stderr.strip().splitlines() if not line.startswith("rc=")]
    assert "rc=2" in proc.stderr, proc.stderr
    assert len(lines) == 1 and lines[0].startswith(f"error: the results store sqlite:///{disk}/s.sqlite is full ("), lines
    assert "everything stored before is kept" in lines[0] and "Traceback" not in proc.stderr
    integrity, stored = proc.stdout.split()[-2:]
    assert integrity == "ok" and int(stored) > 0, proc.stdout


# ----- a store written by a newer causalplan ----------------------------------------------------------------------
def test_a_store_written_by_a_newer_causalplan_is_refused_before_any_work(tmp_path: Path) -> None:
    config = write_config(tmp_path / "c.yaml", name="newer", runs=1)
    path = tmp_path / "s.sqlite"
    run_experiment(load_config(config), path, workers=1, progress=False, limit=2)
    with sqlite3.connect(path) as db:  # what a later version leaves: a migration this one does not know, a column renamed
        db.execute("INSERT INTO migrations VALUES ('m042_rename_reward', '2030-01-01T00:00:00')")
        db.execute("ALTER TABLE episodes RENAME COLUMN reward TO reward_units")
    with pytest.raises(NewerStoreError, match=r"written by a newer causalplan \(migration m042_rename_reward, unknown"):
        Store(path)
    expected = f"error: the results store sqlite:///{path} was written by a newer causalplan (migration m042_rename_reward"
    for args in (["experiment", "run", str(config), "--store", str(path), "--workers", "1", "--no-progress"],
                 ["status", str(path)], ["report", str(path), "--out", str(tmp_path / "r")]):
        line = _one_line(_cli(*args), "upgrade causalplan")
        assert line.startswith(expected), line
    with sqlite3.connect(path) as db:
        assert db.execute("SELECT count(*) FROM episodes").fetchone() == (2,)  # nothing played, nothing written
    assert not (tmp_path / "r").exists()


# ----- waiting for the store, said once ------------------------------------------------------------------------------
class _Said(logging.Handler):
    """The store's lines on the ``causalplan.experiments`` logger; ``waiting`` is set at the first."""

    def __init__(self) -> None:
        super().__init__(logging.WARNING)
        self.lines: list[str] = []
        self.waiting = threading.Event()

    def emit(self, record: logging.LogRecord) -> None:
        self.lines.append(record.getMessage())
        if record.getMessage().startswith("waiting for the results store"):
            self.waiting.set()


def test_a_locked_sqlite_store_is_said_once_with_until_when_and_once_back(tmp_path: Path) -> None:
    path = tmp_path / "s.sqlite"
    st = Store(path)
    said = _Said()
    logger = logging.getLogger("causalplan.experiments")
    logger.addHandler(said)
    holder = sqlite3.connect(path, isolation_level=None)
    holder.execute("BEGIN EXCLUSIVE")  # another process's long write transaction (a `sqlite3` shell, say)
    done = threading.Event()
    errors: list[BaseException] = []

    def write() -> None:
        try:
            st.register(load_config(write_config(tmp_path / "c.yaml", name="locked", runs=1)))
        except BaseException as exc:  # reported below
            errors.append(exc)
        finally:
            done.set()

    thread = threading.Thread(target=write)
    try:
        thread.start()
        assert said.waiting.wait(WAIT_S), "the wait was never said"
        assert not done.wait(3.0)  # still waiting, retrying: and saying nothing more
        holder.execute("COMMIT")
        assert done.wait(WAIT_S)
    finally:
        if holder.in_transaction:
            holder.execute("ROLLBACK")
        holder.close()
        thread.join(WAIT_S)
        logger.removeHandler(said)
        st.close()
    assert not errors, errors
    assert len(said.lines) == 2, said.lines
    waiting, back = said.lines
    assert waiting.startswith(f"waiting for the results store sqlite:///{path} (database is locked): trying again until ")
    assert waiting.endswith("300 s from now, then the run stops")
    assert back.startswith(f"the results store sqlite:///{path} is back after ")
