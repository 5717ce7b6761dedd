"""The results store as the report reads it: opened without changing a file that is not a store,
one experiment picked, and whatever cannot be read turned into one line.

Used by :func:`causalplan.report.build.build_report` and
:func:`causalplan.report.failures.store_failures` (``causalplan report`` and ``causalplan failures``).
"""

from __future__ import annotations

import contextlib
import os
import sqlite3
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any, TypeVar

import sqlalchemy as sa
from sqlalchemy.exc import SQLAlchemyError

from causalplan.errors import ConfigError, one_line
from causalplan.experiments.store import Store

T = TypeVar("T")


def pick_experiment(st: Store, experiment: str | None) -> dict[str, Any]:
    """The stored config of ``experiment`` (with its ``id``), or of the store's only experiment."""
    stored = st.experiments()
    if not stored:
        raise ConfigError(f"the store {st.url} holds no experiment; run `causalplan experiment run` first")
    if experiment is None:
        if len(stored) > 1:
            names = ", ".join(e.id for e in stored)
            raise ConfigError(f"the store {st.url} holds several experiments ({names}); choose one with --experiment")
        return {"id": stored[0].id, **stored[0].config}
    for e in stored:
        if e.id == experiment:
            return {"id": e.id, **e.config}
    raise ConfigError(f"the store {st.url} has no experiment {experiment!r} ({', '.join(e.id for e in stored)})")


def check_sqlite_store(path: Path) -> None:
    """Refuse a file that is not a results store, reading it only (opening it as a store could change it)."""
    try:
        with path.open("rb") as f:
            header = f.read(16)
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read the results store ({exc.strerror or exc})") from None
    if header != b"SQLite format 3\x00":
        raise ConfigError(f"{path}: not a causalplan results store (not an SQLite database file)")
    try:
        with contextlib.closing(sqlite3.connect(f"{path.resolve().as_uri()}?mode=ro", uri=True)) as conn:
            tables = {r[0] for r in conn.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}
    except sqlite3.Error as exc:
        if "readonly" in str(exc) and not os.access(path.parent, os.W_OK):
            raise ConfigError(f"{path}: its folder is read-only, and SQLite needs to write its -shm file beside a "
                              "WAL database to read it; copy the store to a writable folder") from None
        raise ConfigError(f"{path}: not a readable causalplan results store ({one_line(exc)})") from None
    if not {"experiments", "episodes"} <= tables:
        raise ConfigError(f"{path}: not a causalplan results store (it has no experiments table)")
    if "migrations" not in tables:  # a look-alike written by another program: never migrated (written to) here
        raise ConfigError(f"{path}: not a causalplan results store (it has no migrations table)")


def open_store(store: Store | str | Path) -> Store:
    """``store`` as a :class:`Store`, migrated (a store written by an earlier version is brought up to
    date); a path that is missing, a folder or not a results store is a one-line :class:`ConfigError`
    and is never written to. The caller reads it inside :func:`readable`."""
    if isinstance(store, Store):
        st = store
    else:
        if "://" not in str(store):
            if not Path(store).is_file():
                raise ConfigError(f"{store}: no such results store" + (" (it is a folder)" if Path(store).is_dir() else ""))
            check_sqlite_store(Path(store))
        st = Store(store, migrate=False)
    try:
        with readable(store):
            if "experiments" not in sa.inspect(st.engine).get_table_names():
                raise ConfigError(f"{store}: not a causalplan results store (it has no experiments table)")
            st.migrate()  # m003_typed_records, ...
    except BaseException:
        if st is not store:
            st.close()
        raise
    return st


@contextlib.contextmanager
def readable(store: object) -> Iterator[None]:
    """A database error while reading (not SQLite, a damaged or foreign database) becomes one line."""
    try:
        yield
    except (SQLAlchemyError, ValueError) as exc:
        reason = getattr(exc, "orig", None) or exc
        raise ConfigError(f"{store}: not a readable causalplan results store ({one_line(reason)[:200]})") from None


def readable_rows(store: object, rows: Iterable[T]) -> Iterator[T]:
    """``rows`` (read from ``store`` as they are taken) with :func:`readable` around each read only: a database
    error is that one line, a value that is read but is not what it should be is :func:`damaged_rows`'s."""
    it = iter(rows)
    while True:
        with readable(store):
            try:
                row = next(it)
            except StopIteration:
                return
        yield row


@contextlib.contextmanager
def damaged_rows(store: object) -> Iterator[None]:
    """A value the store holds but cannot be read back (hand-edited JSON, a number that is text, a
    config of another shape) becomes one line naming the store, not a traceback."""
    try:
        yield
    except (ValueError, TypeError, KeyError) as exc:
        if os.environ.get("CAUSALPLAN_DEBUG"):
            raise
        tb = exc.__traceback__
        while tb is not None and tb.tb_next is not None:
            tb = tb.tb_next
        at = f" at {Path(tb.tb_frame.f_code.co_filename).name}:{tb.tb_lineno}" if tb is not None else ""
        raise ConfigError(
            f"{store}: a stored value cannot be read ({type(exc).__name__}: {one_line(exc)[:160]}{at}); the store "
            "was changed by hand or by another program, or this is a bug (CAUSALPLAN_DEBUG=1 shows the traceback)"
        ) from None
