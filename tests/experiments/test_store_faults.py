"""Transient database faults are waited out (store/retry.py), against a real PostgreSQL server.

A server restarted mid-run: the run finishes the whole grid, with the rewards of an uninterrupted run.
A server away for longer than the budget: one line naming the store (password masked), exit 2; once it
is back a rerun completes the grid, each episode once. Serialization failures, lock timeouts and
SQLite's "database is locked" are classified as transient; a wrong password and a mistyped address
are not waited for.
"""

from __future__ import annotations

import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import pytest
import sqlalchemy as sa
from experiment_helpers import first_difference, lease_count, query_store, snapshot, stored_count, write_config

from causalplan.errors import ConfigError
from causalplan.experiments import Store, load_config, run_experiment
from causalplan.experiments.grid import expand
from causalplan.experiments.store import StoreUnavailableError
from causalplan.experiments.store.retry import Retrier, transient
from causalplan.objects import CATALOGUE
from pg_helpers import PgServer

#: Bounds on waits (seconds): they tell a hang from a slow machine, never a speed.
WAIT_S = 120


def _config(tmp_path: Path) -> Path:
    # 520 fast episodes (one transaction each): long enough to be cut in two
    return write_config(tmp_path / "faults.yaml", name="faults", objects=list(CATALOGUE), runs=2, seed=9)


def _run(config: Path, store: str, *extra: str) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-m", "causalplan", "experiment", "run", str(config), "--store", store, "--workers", "1",
         "--no-progress", *extra],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )


def _wait_stored(proc: subprocess.Popen[str], store: str, n: int) -> None:
    deadline = time.monotonic() + WAIT_S
    while stored_count(store) < n:
        assert proc.poll() is None, proc.communicate()[1]
        assert time.monotonic() < deadline, f"fewer than {n} episodes stored within {WAIT_S} s"
        time.sleep(0.05)


def _finish(proc: subprocess.Popen[str]) -> tuple[str, str]:
    try:
        return proc.communicate(timeout=WAIT_S)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=30)


def test_a_server_restarted_mid_run_is_waited_out(tmp_path: Path, pg_server: PgServer, pg_url: str) -> None:
    config = _config(tmp_path)
    total = len(expand(load_config(config)))
    proc = _run(config, pg_url)
    try:
        _wait_stored(proc, pg_url, 50)
        pg_server.stop("fast")  # the run's connections get AdminShutdown; new ones are refused
        assert proc.poll() is None, proc.communicate()[1]
        time.sleep(2.0)  # an outage of a few seconds: the run waits (its budget is 300 s)
        assert proc.poll() is None, "the run did not wait for the server"
        pg_server.start()
        out, err = _finish(proc)
    finally:
        pg_server.ensure_running()
    assert proc.returncode == 0, err
    assert "Traceback" not in err, err
    # said once that it waits, for what and until when, and once that the store is back — nothing else
    masked = pg_url.replace(pg_server.password, "***").split("?")[0]
    waiting, back = err.strip().splitlines()
    assert waiting.startswith(f"waiting for the results store {masked}") and "trying again until " in waiting, err
    assert back.startswith(f"the results store {masked}") and " is back after " in back, err
    assert f"{total} episodes played, 0 already stored, {total} in the grid" in out  # it went on where it was
    assert query_store(pg_url, "SELECT count(DISTINCT episode_key) FROM episodes") == stored_count(pg_url) == total
    assert lease_count(pg_url) == 0
    clean = tmp_path / "clean.sqlite"
    run_experiment(load_config(config), clean, workers=1, progress=False)  # uninterrupted, and on SQLite
    a, b = snapshot(pg_url), snapshot(clean)
    assert a == b, first_difference(a, b)


def test_an_outage_past_the_budget_is_one_line_and_a_rerun_completes(
    tmp_path: Path, pg_server: PgServer, pg_url: str
) -> None:
    config = _config(tmp_path)
    total = len(expand(load_config(config)))
    proc = _run(config, pg_url, "--db-retry-s", "2")
    try:
        _wait_stored(proc, pg_url, 50)
        pg_server.stop("fast")
        out, err = _finish(proc)
    finally:
        pg_server.ensure_running()
    assert proc.returncode == 2, (out, err)
    lines = err.strip().splitlines()
    assert len(lines) == 2, err  # the wait said once, then one error line
    waiting, error = lines
    assert waiting.startswith("waiting for the results store postgresql+psycopg://postgres:***@/"), waiting
    assert "2 s from now, then the run stops" in waiting, waiting
    # one mask in every line: the store's user name kept, its password ***; no SQLAlchemy boilerplate
    assert error.startswith("error: the results store postgresql+psycopg://postgres:***@/"), error
    assert "cannot be reached" in error and "rerun" in error and "Background on this error" not in error
    assert pg_server.password not in err + out
    stored = stored_count(pg_url)
    assert 0 < stored < total, f"the run was not cut mid-grid ({stored} of {total})"
    # the server is back: a rerun plays exactly what is missing
    rerun = _run(config, pg_url)
    out, err = _finish(rerun)
    assert rerun.returncode == 0, err
    assert f"{total - stored} episodes played, {stored} already stored, {total} in the grid" in out
    assert query_store(pg_url, "SELECT count(DISTINCT episode_key) FROM episodes") == stored_count(pg_url) == total
    assert lease_count(pg_url) == 0


def test_a_store_never_reached_is_an_error_at_once(tmp_path: Path, pg_server: PgServer, pg_url: str) -> None:
    started = time.monotonic()
    with pytest.raises(ConfigError, match=r"cannot prepare the results store postgresql\+psycopg://postgres:\*\*\*@") as err:
        Store(pg_url.replace(pg_server.password, "wrong-password"))
    assert "wrong-password" not in str(err.value) and pg_server.password not in str(err.value)
    assert "Background on this error" not in str(err.value) and "\n" not in str(err.value)
    with pytest.raises(ConfigError, match="cannot prepare the results store"):
        Store(pg_url.replace(f"host={pg_server.socket_dir}", f"host={tmp_path}"))  # no server there
    assert time.monotonic() - started < WAIT_S  # not the 300 s budget (a bound for a hang, not a speed)


def test_serialization_failures_and_lock_timeouts_are_transient(pg_url: str) -> None:
    engine = sa.create_engine(pg_url)
    with engine.begin() as conn:
        conn.execute(sa.text("CREATE TABLE t (k int PRIMARY KEY, v int)"))
        conn.execute(sa.text("INSERT INTO t VALUES (1, 0), (2, 0)"))
    serializable = engine.execution_options(isolation_level="SERIALIZABLE")
    with serializable.connect() as a, serializable.connect() as b:
        a.begin()
        b.begin()
        a.execute(sa.text("SELECT sum(v) FROM t")).all()
        b.execute(sa.text("SELECT sum(v) FROM t")).all()
        a.execute(sa.text("UPDATE t SET v = 1 WHERE k = 1"))
        b.execute(sa.text("UPDATE t SET v = 1 WHERE k = 2"))
        a.commit()
        with pytest.raises(sa.exc.DBAPIError) as caught:
            b.commit()
    assert transient(caught.value, connected=True) == "serialization failure"
    with engine.connect() as holder, engine.connect() as waiter:
        holder.begin()
        holder.execute(sa.text("SELECT * FROM t WHERE k = 1 FOR UPDATE")).all()
        waiter.begin()
        waiter.execute(sa.text("SET LOCAL lock_timeout = '50ms'"))
        with pytest.raises(sa.exc.DBAPIError) as caught:
            waiter.execute(sa.text("UPDATE t SET v = 2 WHERE k = 1"))
        holder.rollback()
    assert transient(caught.value, connected=True) == "lock timeout"
    with engine.connect() as conn, pytest.raises(sa.exc.DBAPIError) as caught:
        conn.execute(sa.text("SELECT * FROM no_such_table"))
    assert transient(caught.value, connected=True) is None  # a bug is not waited out
    engine.dispose()


def test_sqlite_database_is_locked_is_waited_out(tmp_path: Path) -> None:
    path = tmp_path / "s.sqlite"
    Store(path).close()
    holder = sqlite3.connect(path, isolation_level=None)
    holder.execute("BEGIN EXCLUSIVE")  # another process's long write transaction
    engine = sa.create_engine(f"sqlite:///{path}", connect_args={"timeout": 0.05})
    attempts: list[int] = []

    def write() -> int:
        attempts.append(1)
        if len(attempts) == 3:
            holder.execute("COMMIT")  # the other writer is done
        with engine.begin() as conn:
            conn.execute(sa.text("INSERT INTO migrations VALUES ('x', 'now')"))
        return len(attempts)

    retry = Retrier("sqlite:///s.sqlite", 60.0, engine.dispose)
    retry.connected = True
    assert retry(write) >= 3  # "database is locked" twice, then written
    with pytest.raises(sa.exc.IntegrityError):  # not transient: raised at once
        retry(write)
    holder.execute("BEGIN EXCLUSIVE")

    def locked_out() -> None:
        with engine.begin() as conn:
            conn.execute(sa.text("INSERT INTO migrations VALUES ('y', 'now')"))

    with pytest.raises(StoreUnavailableError, match="database is locked"):  # past the budget: one message
        Retrier("sqlite:///s.sqlite", 0.2, engine.dispose)(locked_out)
    holder.execute("ROLLBACK")
    holder.close()
    engine.dispose()


def _locked() -> sa.exc.OperationalError:
    return sa.exc.OperationalError("INSERT ...", {}, sqlite3.OperationalError("database is locked"))


def test_a_signal_during_a_failed_attempt_stops_the_waiting() -> None:
    """Ctrl-C while the store waits for its database: the run stops at once, whether the signal comes
    between two attempts or during one (held until the attempt ends, then delivered though it failed)."""
    import signal

    from causalplan.experiments.leasing import one_attempt

    attempts: list[int] = []

    def fails_after_a_signal() -> None:
        attempts.append(1)
        if len(attempts) == 2:
            signal.raise_signal(signal.SIGINT)  # arrives during the attempt: held by the guard
        raise _locked()

    previous = signal.signal(signal.SIGINT, signal.default_int_handler)  # however the suite was started
    try:
        started = time.monotonic()
        with pytest.raises(KeyboardInterrupt):
            Retrier("s", 600.0, lambda: None)(fails_after_a_signal, guard=one_attempt)
        assert len(attempts) == 2, "the store went on retrying after the signal"
        assert time.monotonic() - started < WAIT_S  # not the budget (a bound for a hang, not a speed)
    finally:
        signal.signal(signal.SIGINT, previous)
    # without a signal, the failed attempt's error goes on to the retry loop (and past the budget, one line)
    with pytest.raises(StoreUnavailableError, match="database is locked"):
        Retrier("s", 0.1, lambda: None)(lambda: (_ for _ in ()).throw(_locked()), guard=one_attempt)


def test_the_store_options_are_checked_by_their_declaration(tmp_path: Path) -> None:
    from typer.testing import CliRunner

    from causalplan.cli import app

    config = write_config(tmp_path / "c.yaml", objects=["wall_lamp"], runs=1)
    for flag, value in (("--db-retry-s", "-1"), ("--lease-stale-s", "0")):
        result = CliRunner().invoke(app, ["experiment", "run", str(config), "--store", str(tmp_path / "s.sqlite"),
                                          flag, value])
        assert result.exit_code == 2, result.output
        lines = result.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith(f"error: {flag}: option ") and "must be" in lines[0], lines
    result = CliRunner().invoke(app, ["experiment", "run", str(config), "--store", str(tmp_path / "s.sqlite"),
                                      "--db-retry-s", "0", "--lease-stale-s", "5", "--no-progress"])
    assert result.exit_code == 0, result.output
