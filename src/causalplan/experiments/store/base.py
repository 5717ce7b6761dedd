"""The store's connection: opening a URL or path, write transactions that hold the write lock,
SQLite's pragmas, and applying the migrations. :class:`StoreBase` is what the store's parts
(:mod:`.episodes`, :mod:`.leases`, :mod:`.elicitations`) build on."""

from __future__ import annotations

import sqlite3
import time
from collections.abc import Iterator
from contextlib import contextmanager
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import sqlalchemy as sa
from sqlalchemy.engine import Connection, Engine
from sqlalchemy.exc import OperationalError, SQLAlchemyError

from causalplan.errors import ConfigError
from causalplan.experiments.store.migrations import MIGRATIONS
from causalplan.experiments.store.schema import MIGRATIONS_TABLE
from causalplan.limits import short_list
from causalplan.redact import redact


def now_iso() -> str:
    """The current UTC time as stored in ``created_at`` / ``applied_at`` columns."""
    return datetime.now(UTC).isoformat(timespec="milliseconds")


def store_url(store: str | Path) -> str:
    """A SQLAlchemy URL as is; a file path becomes ``sqlite:///ABSOLUTE_PATH`` (folders created)."""
    text = str(store)
    if "://" in text:
        return text
    try:
        path = Path(text).expanduser().resolve()
    except RuntimeError as exc:  # a symlink loop (Python 3.11 raises RuntimeError, later versions OSError)
        raise ConfigError(f"--store {text}: {exc}") from None
    path.parent.mkdir(parents=True, exist_ok=True)
    return f"sqlite:///{path}"


class ReadOnlyStoreError(ConfigError):
    """The store opened but a write to it was refused (nothing was changed)."""


class StoreBase:
    """Open (creating and migrating as needed) the results store at a path or URL."""

    def __init__(self, store: str | Path, *, migrate: bool = True):
        self.url = store_url(store)
        try:
            self.engine: Engine = sa.create_engine(self.url, future=True)
        except (SQLAlchemyError, ImportError, ValueError) as exc:
            raise ConfigError(f"cannot open the results store {store!s}: {exc}") from None
        if self.engine.dialect.name == "sqlite":
            sa.event.listen(self.engine, "connect", _sqlite_pragmas)
            sa.event.listen(self.engine, "begin", _sqlite_begin)
        if migrate:
            self.migrate()

    # ----- schema ---------------------------------------------------------------------
    def applied_migrations(self) -> list[str]:
        with self.engine.connect() as conn:
            if not sa.inspect(conn).has_table("migrations"):
                return []
            return [r[0] for r in conn.execute(sa.select(MIGRATIONS_TABLE.c.name))]

    @contextmanager
    def _write(self) -> Iterator[Connection]:
        """A write transaction that holds the database's write lock from its start (see the package
        docstring), so what it reads stays true until it commits. A store that can be read but not
        written (file mode, immutable file, read-only mount) fails with :class:`ReadOnlyStoreError`."""
        try:
            with self.engine.connect() as conn:
                conn.execution_options(causalplan_write=True)
                with conn.begin():
                    if self.engine.dialect.name == "postgresql":
                        conn.execute(sa.text("SELECT pg_advisory_xact_lock(7270231)"))
                    yield conn
        except OperationalError as exc:
            if "readonly" in str(exc.orig).lower() or "read-only" in str(exc.orig).lower():
                raise ReadOnlyStoreError(
                    f"the results store {redact(self.url)} cannot be written ({exc.orig}); "
                    "check its file's and folder's permissions, or give another --store"
                ) from None
            raise

    def migrate(self, upto: str | None = None) -> list[str]:
        """Apply the migrations not yet applied (each in its own transaction); return their names.

        Safe when several processes start on one store at once: each migration re-checks, under
        the write lock, that no other process applied it meanwhile."""
        done: list[str] = []
        try:
            with self._write() as conn:
                tables = set(sa.inspect(conn).get_table_names())
                if tables and MIGRATIONS_TABLE.name not in tables:  # another program's database: not adopted
                    raise ConfigError(
                        f"{redact(self.url)} is not a causalplan results store (it holds the tables "
                        f"{short_list(sorted(tables))} and no migrations table); give a new file or a results store"
                    )
                MIGRATIONS_TABLE.create(conn, checkfirst=True)
            for name, fn in MIGRATIONS:
                with self._write() as conn:
                    applied = {r[0] for r in conn.execute(sa.select(MIGRATIONS_TABLE.c.name))}
                    if name not in applied:
                        fn(conn)
                        conn.execute(sa.insert(MIGRATIONS_TABLE).values(name=name, applied_at=now_iso()))
                        done.append(name)
                if name == upto:
                    break
        except SQLAlchemyError as exc:
            raise ConfigError(f"cannot prepare the results store {self.url}: {exc}") from None
        return done

    def close(self) -> None:
        self.engine.dispose()

    def __enter__(self) -> StoreBase:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _sqlite_pragmas(dbapi_conn: Any, _record: Any) -> None:
    cur = dbapi_conn.cursor()
    cur.execute("PRAGMA busy_timeout=30000")  # first: switching to WAL needs a lock another starter may hold
    tables = {r[0] for r in cur.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}
    # another program's database is left as it is (Store.migrate refuses it); a new file or a store goes to WAL.
    # SQLite may answer SQLITE_BUSY to the journal-mode switch without calling the busy handler when
    # another process is switching the same fresh file at the same moment: retry it for a while.
    for attempt in range(100 if not tables or MIGRATIONS_TABLE.name in tables else 0):
        try:
            cur.execute("PRAGMA journal_mode=WAL")
            break
        except sqlite3.OperationalError as exc:
            if "locked" not in str(exc) or attempt == 99:
                raise
            time.sleep(0.05 + 0.01 * attempt)
    cur.execute("PRAGMA synchronous=NORMAL")
    cur.execute("PRAGMA foreign_keys=ON")
    cur.close()
    # SQLAlchemy, not the sqlite3 module, begins transactions (_sqlite_begin), so they can be IMMEDIATE
    dbapi_conn.isolation_level = None


def _sqlite_begin(conn: Connection) -> None:
    """Write transactions (:meth:`StoreBase._write`) take the write lock at BEGIN; reads stay deferred."""
    conn.exec_driver_sql("BEGIN IMMEDIATE" if conn.get_execution_options().get("causalplan_write") else "BEGIN")
