"""The store's connection: opening a URL or path, write transactions that hold the write lock,
SQLite's pragmas, applying the migrations, the database's clock, and running every operation within
the retry budget (:mod:`.retry`). :class:`StoreBase` is what the store's parts (:mod:`.episodes`,
:mod:`.leases`, :mod:`.elicitations`) build on.

A store URL's password never leaves the object: :attr:`StoreBase.url` is the URL as messages, reports
and summaries show it (``postgresql+psycopg://user:***@host/db``); the engine alone holds the real one."""

from __future__ import annotations

import sqlite3
import time
from collections.abc import Callable, Iterator
from contextlib import AbstractContextManager, contextmanager
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, TypeVar

import sqlalchemy as sa
from sqlalchemy.engine import Connection, Engine
from sqlalchemy.exc import OperationalError, SQLAlchemyError

from causalplan.errors import ConfigError
from causalplan.experiments.store.migrations import MIGRATIONS
from causalplan.experiments.store.retry import Retrier, StoreOptions, db_error_text
from causalplan.experiments.store.schema import MIGRATIONS_TABLE
from causalplan.limits import short_list
from causalplan.redact import install_log_filter, redact_password, register_secret

T = TypeVar("T")

#: Seconds to wait for a PostgreSQL server to accept a connection (a URL may set its own ``connect_timeout``).
CONNECT_TIMEOUT_S = 10
#: Seconds SQLite itself waits for another connection's write lock (its busy timeout); past them the store's
#: retrier waits on, within its budget, and says it is waiting (a lock held by another process is said, not silent).
SQLITE_BUSY_TIMEOUT_S = 5.0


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


class NewerStoreError(ConfigError):
    """The store was written by a newer causalplan (a migration this version does not know): not used."""


class StoreBase:
    """Open (creating and migrating as needed) the results store at a path or URL. ``options``: the
    retry budget and the lease stale time (:class:`~causalplan.experiments.store.retry.StoreOptions`)."""

    def __init__(self, store: str | Path, *, migrate: bool = True, options: StoreOptions | None = None):
        secret_url = store_url(store)
        self.url = redact_password(secret_url) or secret_url  # what every message shows: no password
        self.options = options or StoreOptions()
        try:
            url = sa.engine.make_url(secret_url)
            register_secret(url.password if isinstance(url.password, str) else None)  # masked in any text from now on
            if url.password:
                install_log_filter()
            kwargs: dict[str, Any] = {}
            if url.get_backend_name() != "sqlite":
                kwargs["pool_pre_ping"] = True  # a pooled connection the server dropped is replaced, not used
            if url.get_backend_name() == "postgresql" and "connect_timeout" not in url.query:
                kwargs["connect_args"] = {"connect_timeout": CONNECT_TIMEOUT_S}
            self.engine: Engine = sa.create_engine(url, future=True, **kwargs)
        except (SQLAlchemyError, ImportError, ValueError) as exc:
            raise ConfigError(f"cannot open the results store {redact_password(str(store))}: {db_error_text(exc)}") from None
        if self.engine.dialect.name == "sqlite":
            sa.event.listen(self.engine, "connect", _sqlite_pragmas)
            sa.event.listen(self.engine, "begin", _sqlite_begin)
        self._retry = Retrier(self.url, self.options.retry_s, self.engine.dispose)
        if migrate:
            self.migrate()

    # ----- running operations within the retry budget -----------------------------------
    def _transaction(
        self, op: Callable[[Connection], T], *, retry: bool = True,
        guard: Callable[[], AbstractContextManager[Any]] | None = None,
    ) -> T:
        """``op(conn)`` in one write transaction (:meth:`_write`), run again, whole, on a transient
        database fault until the retry budget is spent (``retry=False``: one attempt)."""
        def attempt() -> T:
            with self._write() as conn:
                return op(conn)
        return self._retry(attempt, retry=retry, guard=guard)

    def _read(self, op: Callable[[Connection], T], *, retry: bool = True) -> T:
        """``op(conn)`` on a connection of its own (reads), within the retry budget like :meth:`_transaction`."""
        def attempt() -> T:
            with self.engine.connect() as conn:
                return op(conn)
        return self._retry(attempt, retry=retry)

    def _retrying(self, op: Callable[[], T], *, retry: bool = True,
                  guard: Callable[[], AbstractContextManager[Any]] | None = None) -> T:
        """``op()`` (several transactions that are one unit of work) within the retry budget."""
        return self._retry(op, retry=retry, guard=guard)

    def db_now(self, conn: Connection) -> float:
        """The database's clock, in seconds since the epoch: lease ages are measured on it, so runs on
        machines whose clocks disagree agree on them (:meth:`db_now_sql`)."""
        return float(conn.execute(sa.select(self.db_now_sql())).scalar_one())

    def db_now_sql(self) -> Any:
        """The database's clock as an SQL expression (seconds since the epoch, a float), for a statement that reads
        or writes lease times without a query of its own: PostgreSQL's ``clock_timestamp()``; SQLite's own, which
        is its host's; another database: this host's, as a literal."""
        dialect = self.engine.dialect.name
        if dialect == "postgresql":
            return sa.cast(sa.func.extract("epoch", sa.func.clock_timestamp()), sa.Float)
        if dialect == "sqlite":
            return sa.cast((sa.func.julianday("now") - 2440587.5) * 86400.0, sa.Float)
        return sa.literal(time.time(), sa.Float)

    # ----- schema ---------------------------------------------------------------------
    def applied_migrations(self) -> list[str]:
        def read(conn: Connection) -> list[str]:
            if not sa.inspect(conn).has_table("migrations"):
                return []
            return [r[0] for r in conn.execute(sa.select(MIGRATIONS_TABLE.c.name))]
        return self._read(read)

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
                    f"the results store {self.url} cannot be written ({exc.orig}); "
                    "check its file's and folder's permissions, or give another --store"
                ) from None
            raise

    def migrate(self, upto: str | None = None) -> list[str]:
        """Apply the migrations not yet applied (each in its own transaction); return their names.

        Safe when several processes start on one store at once: each migration re-checks, under
        the write lock, that no other process applied it meanwhile."""
        done: list[str] = []

        def prepare(conn: Connection) -> None:
            tables = set(sa.inspect(conn).get_table_names())
            if tables and MIGRATIONS_TABLE.name not in tables:  # another program's database: not adopted
                raise ConfigError(
                    f"{self.url} is not a causalplan results store (it holds the tables "
                    f"{short_list(sorted(tables))} and no migrations table); give a new file or a results store"
                )
            MIGRATIONS_TABLE.create(conn, checkfirst=True)
            self._refuse_newer(conn)

        def apply(name: str, fn: Callable[[Connection], None]) -> Callable[[Connection], None]:
            def op(conn: Connection) -> None:
                applied = {r[0] for r in conn.execute(sa.select(MIGRATIONS_TABLE.c.name))}
                if name not in applied:
                    fn(conn)
                    conn.execute(sa.insert(MIGRATIONS_TABLE).values(name=name, applied_at=now_iso()))
                    if name not in done:
                        done.append(name)
            return op

        try:
            self._transaction(prepare)
            for name, fn in MIGRATIONS:
                self._transaction(apply(name, fn))
                if name == upto:
                    break
        except SQLAlchemyError as exc:
            raise ConfigError(f"cannot prepare the results store {self.url}: {db_error_text(exc)}") from None
        return done

    def check_version(self) -> None:
        """Refuse a store a newer causalplan wrote (:meth:`_refuse_newer`) without writing to it: what a reader
        that does not migrate (``status``) checks before it reads."""
        def check(conn: Connection) -> None:
            if sa.inspect(conn).has_table(MIGRATIONS_TABLE.name):
                self._refuse_newer(conn)
        self._read(check)

    def _refuse_newer(self, conn: Connection) -> None:
        """A store whose applied migrations include one this version does not know was written by a newer
        causalplan: its tables may have columns renamed or meaning changed, so nothing here reads or writes it
        (one line, before any work: a run would play its episodes and fail to store them)."""
        known = {name for name, _ in MIGRATIONS}
        unknown = sorted({r[0] for r in conn.execute(sa.select(MIGRATIONS_TABLE.c.name))} - known)
        if unknown:
            import causalplan

            raise NewerStoreError(
                f"the results store {self.url} was written by a newer causalplan (migration"
                f"{'s' * (len(unknown) > 1)} {short_list(unknown)}, unknown to causalplan {causalplan.__version__}, "
                "which knows up to " f"{MIGRATIONS[-1][0]}); upgrade causalplan to use it, or give another --store"
            )

    def close(self) -> None:
        self.engine.dispose()

    def __enter__(self) -> StoreBase:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _sqlite_pragmas(dbapi_conn: Any, _record: Any) -> None:
    cur = dbapi_conn.cursor()
    # first: switching to WAL needs a lock another starter may hold. Past it the store's retrier waits, saying so
    cur.execute(f"PRAGMA busy_timeout={int(SQLITE_BUSY_TIMEOUT_S * 1000)}")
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
