"""SQLite response cache: a rerun with the same seed is free and identical (STYLE: lmms-eval, inspect_ai).

The key is a SHA-256 over backend name, model, the backend's declared options, its identity, the
plugin that provides it, messages, generation settings and sample index (:func:`cache_key`). The
plugin is its distribution's name and version (:func:`~causalplan.plugins.plugin_key`; for an editable
install also a digest of its code), so a plugin's new version is never served its old version's
answers; a built-in backend has none, and its keys are those of earlier versions. The options are every option
the backend's declaration lists that is not operational (:data:`~causalplan.options.OPERATIONAL`:
timeouts), a file option by its content's digest
(:meth:`~causalplan.llm.backends.registry.ResolvedBackend.cache_options`): a plugin backend need do
nothing for a changed option to miss the cache. The identity is what else changes answers
(:attr:`~causalplan.llm.backends.base.LLMBackend.identity`): for an HTTP backend the normalised
endpoint (``scheme://host:port/path``, credentials and query dropped), so a dead or another
server is never answered from this one's answers; for a GGUF model a digest of the file
(size, mtime, SHA-256 of its first and last MiB), so another file under the same name never
is. An empty answer is never stored. Every stored response keeps its token counts and
latency; every call through :class:`CachedBackend` (hit or miss) is also appended to the
``calls`` table.
The schema changes only through the named, append-only :data:`MIGRATIONS`.

Default location: ``$CAUSALPLAN_CACHE_DIR/llm_cache.sqlite``, else
``~/.cache/causalplan/llm_cache.sqlite``.

**A cache that cannot be used** never becomes a traceback, and nothing stored in it is deleted:

- *Damaged* — not an SQLite database, a malformed (e.g. truncated) one, or a database that is
  not a causalplan response cache (other tables, or ours with other columns): nothing is
  written into it (not even the WAL journal mode) and
  - a file the user named (``cache_path``) is left as it is: a one-line
    :class:`~causalplan.errors.ConfigError` names it and says what to do (delete or move it,
    another ``cache_path``, or ``cache=false`` / ``--no-cache``);
  - the *default* file (on without being asked for, for the embedded model) is **set aside**:
    renamed, with its ``-wal``/``-shm``/``-journal`` companions, to
    ``llm_cache.sqlite.damaged-<YYYYmmddTHHMMSS>``, a one-line ``warning:`` on stderr says so, and
    an empty cache is started in its place. Damage found later, in the middle of a run, is
    handled the same way (set aside and carry on for the default file, a one-line
    :class:`~causalplan.errors.BackendError` for a named one). A file another process set aside or
    replaced meanwhile is never renamed twice (its inode is compared first).
- *Unusable* — its folder cannot be created (``$CAUSALPLAN_CACHE_DIR`` is a file…), the path is a
  folder or another non-regular file, or the file or its folder is read-only, or SQLite cannot
  open or write it: always a one-line :class:`~causalplan.errors.ConfigError` (at open) or
  :class:`~causalplan.errors.BackendError` (during a run), for the default file as for a named
  one. There is no silent fallback to running uncached: a cache turned on is what makes a rerun
  free and identical (and a paid API run cheap), so losing it is for the user to choose
  (``cache=false`` / ``--no-cache``).
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import re
import sqlite3
import stat
import sys
import threading
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any, TypeVar

from causalplan.errors import BackendError, ConfigError, TransientBackendError
from causalplan.limits import short_list
from causalplan.processes import host_id, is_gone, same_host, start_ticks

from .backends.base import LLMBackend, LLMRequest, LLMResponse, remaining_s
from .wrappers import Wrapper

#: (name, SQL) pairs, applied once each, in order. Append only.
MIGRATIONS: list[tuple[str, str]] = [
    (
        "m001_responses",
        """
        CREATE TABLE responses (
            key TEXT PRIMARY KEY,
            backend TEXT NOT NULL,
            model TEXT NOT NULL,
            sample_index INTEGER NOT NULL,
            request TEXT NOT NULL,
            response TEXT NOT NULL,
            prompt_tokens INTEGER,
            completion_tokens INTEGER,
            latency_s REAL,
            created_at REAL NOT NULL
        )
        """,
    ),
    (
        "m002_calls",
        """
        CREATE TABLE calls (
            id INTEGER PRIMARY KEY AUTOINCREMENT,
            key TEXT NOT NULL,
            cache_hit INTEGER NOT NULL,
            prompt_tokens INTEGER,
            completion_tokens INTEGER,
            cached_prompt_tokens INTEGER,
            latency_s REAL,
            at REAL NOT NULL
        )
        """,
    ),
    (
        "m003_inflight",
        """
        CREATE TABLE inflight (
            key TEXT PRIMARY KEY,
            owner TEXT NOT NULL,
            host TEXT NOT NULL,
            pid INTEGER NOT NULL,
            started_at REAL NOT NULL
        )
        """,
    ),
]


#: The environment variable naming the default cache's folder.
CACHE_DIR_ENV = "CAUSALPLAN_CACHE_DIR"

#: Columns the cache reads and writes, per table (a table without them is not ours).
_COLUMNS: dict[str, frozenset[str]] = {
    "_migrations": frozenset({"name", "applied_at"}),
    "responses": frozenset({"key", "backend", "model", "sample_index", "request", "response", "prompt_tokens",
                            "completion_tokens", "latency_s", "created_at"}),
    "calls": frozenset({"id", "key", "cache_hit", "prompt_tokens", "completion_tokens", "cached_prompt_tokens",
                        "latency_s", "at"}),
    "inflight": frozenset({"key", "owner", "host", "pid", "started_at"}),
}
#: SQLite's result codes for a file that is not (or no longer) a sound database.
_DAMAGE_CODES = ("SQLITE_NOTADB", "SQLITE_CORRUPT")
#: Files SQLite keeps beside a database (set aside with it).
_COMPANIONS = ("-wal", "-shm", "-journal")

_T = TypeVar("_T")


def cache_dir() -> Path:
    """The user's cache folder: ``$CAUSALPLAN_CACHE_DIR``, else ``~/.cache/causalplan``."""
    root = os.environ.get(CACHE_DIR_ENV)
    return Path(root).expanduser() if root else Path.home() / ".cache" / "causalplan"


def default_cache_path() -> Path:
    return cache_dir() / "llm_cache.sqlite"


class _Damaged(Exception):
    """The file is not a sound causalplan response cache (internal: set aside, or a ConfigError)."""

    def __init__(self, reason: str, file_id: tuple[int, int] | None):
        super().__init__(reason)
        self.file_id = file_id


def _is_damage(exc: sqlite3.Error) -> bool:
    return str(getattr(exc, "sqlite_errorname", "") or "").startswith(_DAMAGE_CODES)


def _file_id(path: Path) -> tuple[int, int] | None:
    try:
        st = os.stat(path)
    except OSError:
        return None
    return st.st_dev, st.st_ino


def _migration_table(sql: str) -> str:
    m = re.search(r"CREATE\s+TABLE\s+(\w+)", sql, re.IGNORECASE)
    assert m is not None, sql
    return m.group(1)


def cache_key(
    backend: str,
    model: str,
    request: LLMRequest,
    identity: dict[str, Any] | None = None,
    options: dict[str, Any] | None = None,
    plugin: Mapping[str, str] | None = None,
) -> str:
    """SHA-256 of the canonical JSON of (backend, model, options, identity, plugin, messages, settings, sample index).

    ``options`` (the backend's declared options that are not operational), ``identity`` (its
    endpoint, model-file digest...) and ``plugin`` (the distribution of a backend a plugin provides:
    :meth:`~causalplan.llm.backends.registry.ResolvedBackend.cache_plugin`) are left out of the JSON when
    empty — a built-in backend's key is what it was before any of them. ``request.step`` is not part
    of the key: the messages determine it.
    """
    payload: dict[str, Any] = {
        "backend": backend,
        "model": model,
        "messages": [m.model_dump() for m in request.messages],
        "settings": request.settings.model_dump(),
        "sample_index": request.sample_index,
    }
    if identity:
        payload["identity"] = identity
    if options:
        payload["options"] = options
    if plugin:
        payload["plugin"] = dict(plugin)
    return hashlib.sha256(json.dumps(payload, sort_keys=True, ensure_ascii=False).encode()).hexdigest()


class ResponseCache:
    """The SQLite store. Safe to share between threads of one process.

    ``set_aside``: whether a damaged file is renamed and replaced by an empty cache (the default
    file: ``path`` None) or refused with a :class:`~causalplan.errors.ConfigError` (a file the user
    named). See the module docstring.
    """

    def __init__(self, path: str | os.PathLike[str] | None = None, *, set_aside: bool | None = None):
        self.path = Path(path).expanduser() if path is not None else default_cache_path()
        self.set_aside = path is None if set_aside is None else set_aside
        self._lock = threading.Lock()
        self._flights: dict[str, threading.Event] = {}  # keys a thread of this process is sending (lead / land)
        self._flights_lock = threading.Lock()
        self._opened_id: tuple[int, int] | None = None  # (device, inode) of the file the connection has open
        self._db = self._connect()

    # ----- opening -----------------------------------------------------------------------------
    def _where(self) -> str:
        return f"LLM response cache {self.path}"

    def _advice(self) -> str:
        other = f"set {CACHE_DIR_ENV} to another folder" if self.set_aside else "give another cache_path"
        return f"{other}, or run without the cache (option cache=false, --no-cache)"

    def _connect(self) -> sqlite3.Connection:
        """A connection to a sound cache file (a damaged default file set aside first)."""
        for _ in range(3):  # another process may set the file aside or replace it meanwhile
            try:
                db, self._opened_id = self._open()
                return db
            except _Damaged as exc:
                if not self.set_aside:
                    raise ConfigError(
                        f"{self._where()}: the file is damaged or not a causalplan response cache ({exc}); "
                        f"delete or move it, {self._advice()}"
                    ) from None
                self._put_aside(str(exc), exc.file_id)
        raise ConfigError(f"{self._where()}: the file keeps being replaced by a damaged one; {self._advice()}")

    def _open(self) -> tuple[sqlite3.Connection, tuple[int, int] | None]:
        folder = self.path.parent
        if folder.exists() and not folder.is_dir():
            raise ConfigError(f"{self._where()}: its folder {folder} is a file, not a folder; {self._advice()}")
        try:
            folder.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise ConfigError(
                f"{self._where()}: cannot create its folder {folder} ({exc.strerror or exc}); {self._advice()}"
            ) from None
        try:
            mode: int | None = os.stat(self.path).st_mode
        except FileNotFoundError:
            mode = None
        except OSError as exc:
            raise ConfigError(f"{self._where()}: cannot open the file ({exc.strerror or exc}); {self._advice()}") from None
        if mode is not None and not stat.S_ISREG(mode):
            raise ConfigError(
                f"{self._where()}: not a regular file (a folder, device or pipe); {self._advice()}"
            )
        if not os.access(folder, os.W_OK | os.X_OK) or (mode is not None and not os.access(self.path, os.W_OK)):
            which = "the file" if mode is not None and not os.access(self.path, os.W_OK) else f"its folder {folder}"
            raise ConfigError(f"{self._where()}: {which} is read-only, so the cache cannot be written; {self._advice()}")
        db: sqlite3.Connection | None = None
        file_id: tuple[int, int] | None = None
        try:
            db = sqlite3.connect(str(self.path), check_same_thread=False, timeout=30)
            file_id = _file_id(self.path)
            missing = self._missing_migrations(db, file_id)  # reads only: a foreign file is not written to
            with contextlib.suppress(sqlite3.OperationalError):  # WAL: parallel experiment processes share the file
                db.execute("PRAGMA journal_mode=WAL")
            if missing:
                self._migrate(db, file_id)
            return db, file_id
        except _Damaged:
            if db is not None:
                db.close()
            raise
        except sqlite3.Error as exc:
            if db is not None:
                with contextlib.suppress(sqlite3.Error):
                    db.close()
            if _is_damage(exc):
                raise _Damaged(str(exc), file_id) from None
            raise ConfigError(f"{self._where()}: cannot open or write the file ({exc}); {self._advice()}") from None

    def _missing_migrations(self, db: sqlite3.Connection, file_id: tuple[int, int] | None) -> list[tuple[str, str]]:
        """The migrations not yet applied; raises :class:`_Damaged` for a database that is not a response cache."""
        tables = [r[0] for r in db.execute("SELECT name FROM sqlite_master WHERE type = 'table'")]
        ours = [t for t in tables if not t.startswith("sqlite_")]
        if not ours:
            return list(MIGRATIONS)
        if "_migrations" not in ours:
            raise _Damaged(f"it holds other tables: {short_list(sorted(ours))}", file_id)
        for table in ours:
            if table in _COLUMNS:
                columns = {r[1] for r in db.execute(f"PRAGMA table_info({table})")}
                if not _COLUMNS[table] <= columns:
                    raise _Damaged(f"its table {table} has other columns: {short_list(sorted(columns))}", file_id)
        done = {r[0] for r in db.execute("SELECT name FROM _migrations")}
        missing = [(name, sql) for name, sql in MIGRATIONS if name not in done]
        for _, sql in missing:
            if _migration_table(sql) in ours:
                raise _Damaged(f"its table {_migration_table(sql)} was not made by causalplan", file_id)
        return missing

    def _migrate(self, db: sqlite3.Connection, file_id: tuple[int, int] | None) -> None:
        """Apply the missing migrations in one write transaction (checked again under the write lock:
        another process may be migrating the same new file)."""
        db.execute("BEGIN IMMEDIATE")
        try:
            missing = self._missing_migrations(db, file_id)
            if missing:
                db.execute("CREATE TABLE IF NOT EXISTS _migrations (name TEXT PRIMARY KEY, applied_at REAL)")
            for name, sql in missing:
                db.execute(sql)
                db.execute("INSERT INTO _migrations VALUES (?, ?)", (name, time.time()))
            db.commit()
        except BaseException:
            with contextlib.suppress(sqlite3.Error):
                db.rollback()
            raise

    def _put_aside(self, reason: str, file_id: tuple[int, int] | None) -> None:
        """Rename the damaged default file (and its companions) to ``<name>.damaged-<timestamp>``, with a warning.

        Nothing is renamed when the file at the path is no longer the one found damaged (another
        process set it aside or replaced it): the caller opens the path again."""
        if file_id is None or _file_id(self.path) != file_id:
            return
        stamp = time.strftime("%Y%m%dT%H%M%S")
        target = self.path.with_name(f"{self.path.name}.damaged-{stamp}")
        n = 1
        while any(Path(f"{target}{s}").exists() for s in ("", *_COMPANIONS)):
            n += 1
            target = self.path.with_name(f"{self.path.name}.damaged-{stamp}-{n}")
        try:
            os.rename(self.path, target)
            for suffix in _COMPANIONS:
                companion = Path(f"{self.path}{suffix}")
                if companion.exists():
                    os.rename(companion, f"{target}{suffix}")
        except OSError as exc:
            raise ConfigError(
                f"{self._where()}: the file is damaged ({reason}) and cannot be set aside ({exc.strerror or exc}); "
                f"delete or move it, {self._advice()}"
            ) from None
        print(
            f"warning: {self._where()} is damaged ({reason}); set aside as {target.name}, starting an empty cache",
            file=sys.stderr,
        )

    # ----- use ---------------------------------------------------------------------------------
    def _run(self, what: str, fn: Callable[[sqlite3.Connection], _T]) -> _T:
        """``fn(connection)`` under the lock; a damaged default file found now is set aside and the
        operation done on the new cache, any other SQLite failure is one :class:`BackendError` line."""
        with self._lock:
            try:
                return fn(self._db)
            except sqlite3.Error as exc:
                if not (_is_damage(exc) and self.set_aside):
                    raise self._failure(what, exc) from None
                with contextlib.suppress(sqlite3.Error):
                    self._db.close()
                self._put_aside(str(exc), self._opened_id)
                self._db = self._connect()
            try:
                return fn(self._db)
            except sqlite3.Error as exc:
                raise self._failure(what, exc) from None

    def _failure(self, what: str, exc: sqlite3.Error) -> BackendError:
        if _is_damage(exc):
            return BackendError(
                f"{self._where()}: the file is damaged ({exc}) while {what}; delete or move it, {self._advice()}"
            )
        return BackendError(f"{self._where()}: {what} failed ({exc}); {self._advice()}")

    def get(self, key: str) -> LLMResponse | None:
        row = self._run(
            "reading an answer", lambda db: db.execute("SELECT response FROM responses WHERE key = ?", (key,)).fetchone()
        )
        if not row:
            return None
        try:
            return LLMResponse.model_validate_json(row[0])
        except ValueError as exc:
            first = _first_line(exc)
            raise BackendError(
                f"{self._where()}: the stored answer {key[:12]}… cannot be read ({first}); "
                f"delete or move the file, {self._advice()}"
            ) from None

    def put(self, key: str, backend: str, model: str, request: LLMRequest, response: LLMResponse) -> None:
        values = (
            key,
            backend,
            model,
            request.sample_index,
            request.model_dump_json(),
            response.model_dump_json(),
            response.prompt_tokens,
            response.completion_tokens,
            response.latency_s,
            time.time(),
        )

        def put(db: sqlite3.Connection) -> None:
            with db:
                db.execute("INSERT OR REPLACE INTO responses VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?)", values)

        self._run("storing an answer", put)

    def log_call(self, key: str, response: LLMResponse) -> None:
        values = (
            key,
            int(response.cache_hit),
            response.prompt_tokens,
            response.completion_tokens,
            response.cached_prompt_tokens,
            response.latency_s,
            time.time(),
        )

        def log(db: sqlite3.Connection) -> None:
            with db:
                db.execute(
                    "INSERT INTO calls (key, cache_hit, prompt_tokens, completion_tokens, cached_prompt_tokens,"
                    " latency_s, at) VALUES (?, ?, ?, ?, ?, ?, ?)",
                    values,
                )

        self._run("logging a call", log)

    # ----- requests in flight (single flight across threads and processes) --------------------
    def _claim(self, key: str) -> bool:
        """Take the flight of ``key`` for this process in the file: True unless another live process holds it."""
        owner, host, pid = _me()

        def claim(db: sqlite3.Connection) -> bool:
            db.execute("BEGIN IMMEDIATE")
            try:
                row = db.execute("SELECT owner, host, pid, started_at FROM inflight WHERE key = ?", (key,)).fetchone()
                if row is not None and row[0] != owner and not _lost(row):
                    db.rollback()
                    return False
                db.execute("INSERT OR REPLACE INTO inflight VALUES (?, ?, ?, ?, ?)", (key, owner, host, pid, time.time()))
                db.commit()
                return True
            except BaseException:
                with contextlib.suppress(sqlite3.Error):
                    db.rollback()
                raise

        return self._run("noting a request in flight", claim)

    def _flying(self, key: str) -> bool:
        """Whether another live process has ``key``'s request in flight (and its answer is not stored yet)."""
        def look(db: sqlite3.Connection) -> bool:
            if db.execute("SELECT 1 FROM responses WHERE key = ?", (key,)).fetchone():
                return False
            row = db.execute("SELECT owner, host, pid, started_at FROM inflight WHERE key = ?", (key,)).fetchone()
            return row is not None and row[0] != _me()[0] and not _lost(row)

        return self._run("looking at a request in flight", look)

    def lead(self, key: str) -> bool:
        """Become the one caller that sends ``key``'s request: True when no other thread of this process and no
        live other process sharing the file is sending it (then :meth:`land` must follow), else False (then
        :meth:`wait_for` it)."""
        with self._flights_lock:
            if key in self._flights:
                return False
            self._flights[key] = threading.Event()
        try:
            if self._claim(key):
                return True
        except BaseException:
            self._land_here(key)
            raise
        self._land_here(key)
        return False

    def land(self, key: str) -> None:
        """The request of a key :meth:`lead` gave this caller is answered (and stored) or failed."""
        owner = _me()[0]
        try:
            def release(db: sqlite3.Connection) -> None:
                with db:
                    db.execute("DELETE FROM inflight WHERE key = ? AND owner = ?", (key, owner))

            self._run("ending a request in flight", release)
        finally:
            self._land_here(key)

    def _land_here(self, key: str) -> None:
        with self._flights_lock:
            event = self._flights.pop(key, None)
        if event is not None:
            event.set()

    def wait_for(self, key: str, timeout_s: float) -> None:
        """Wait until ``key``'s answer is stored or nobody sends it any more (its sender failed), at most ``timeout_s``."""
        end = time.monotonic() + max(timeout_s, 0.0)
        with self._flights_lock:
            event = self._flights.get(key)
        if event is not None:  # another thread of this process sends it
            event.wait(max(timeout_s, 0.0))
            return
        delay = _POLL_S[0]
        while time.monotonic() < end and self._flying(key):  # another process sends it
            time.sleep(min(delay, max(end - time.monotonic(), 0.0)))
            delay = min(_POLL_S[1], delay * 1.5)

    def __len__(self) -> int:
        return int(self._run("counting the answers", lambda db: db.execute("SELECT COUNT(*) FROM responses").fetchone()[0]))

    def close(self) -> None:
        with self._lock, contextlib.suppress(sqlite3.Error):
            self._db.close()


#: A request in flight older than this is taken as lost, whoever sends it (a process on another machine
#: sharing the file cannot be asked whether it lives): longer than a step's whole time budget.
MAX_FLIGHT_S = 900.0
#: How often a caller waiting for another process's identical request looks at the file (first, at most).
_POLL_S = (0.02, 0.25)


def _me() -> tuple[str, str, int]:
    """This process as the owner of requests in flight: (owner id with the pid's start time, host identity
    (:func:`~causalplan.processes.host_id`), pid)."""
    pid = os.getpid()
    start = start_ticks(pid)
    host = host_id()
    return f"{host}:{pid}.{start}", host, pid


def _lost(row: Any) -> bool:
    """Whether a request in flight (owner, host, pid, started_at) has no live sender: its process is gone on
    this machine (its host identity: machine, boot and pid namespace), or it is older than :data:`MAX_FLIGHT_S`."""
    owner, host, pid, started_at = row
    if time.time() - float(started_at) > MAX_FLIGHT_S:
        return True
    if not same_host(str(host)):
        return False
    return is_gone(int(pid), str(owner).rpartition(".")[2])


def _first_line(exc: Exception) -> str:
    """The first line of an exception's message (a pydantic error lists every field)."""
    text = str(exc).strip().splitlines()
    return text[0] if text else type(exc).__name__


_OPEN: dict[Path, ResponseCache] = {}
_OPEN_LOCK = threading.Lock()


def open_cache(path: str | os.PathLike[str] | None = None) -> ResponseCache:
    """One :class:`ResponseCache` per file per process."""
    p = (Path(path).expanduser() if path is not None else default_cache_path()).resolve()
    with _OPEN_LOCK:
        if p not in _OPEN:
            _OPEN[p] = ResponseCache(p, set_aside=path is None)
        return _OPEN[p]


class CachedBackend(Wrapper):
    """Serves a request from the cache when it can, otherwise asks ``inner`` and stores the answer.

    ``options``: the backend's declared options the key covers
    (:meth:`~causalplan.llm.backends.registry.ResolvedBackend.cache_options`; none for a backend object);
    ``plugin``: the plugin that provides the backend (:meth:`~causalplan.llm.backends.registry.ResolvedBackend.cache_plugin`;
    none for a built-in).
    A hit returns the stored response with ``cache_hit=True``, ``cost_usd`` 0 and ``latency_s`` of the
    lookup. An answer with no text is passed on but not stored. (``--no-cache`` does not wrap
    the backend in a cache at all: :func:`wrap_backend`.)

    **Single flight**: identical requests (one key) in flight together are sent once — the llm and llm+hcm
    episodes of a grid cell ask the same first question at the same moment, so do two workers or two
    processes sharing the file. The first caller leads (:meth:`ResponseCache.lead`: no other thread of this
    process and no live process sharing the file sends it); the others wait for its answer
    (:meth:`ResponseCache.wait_for`, within the step's time budget) and get it from the cache as a hit. A
    leader that fails leaves the key to the next caller, which leads in its turn. The retries sit above the
    cache (:func:`~causalplan.llm.resolve.wrap_backend`), so a retry after a fault looks in the cache first.
    """

    def __init__(self, inner: LLMBackend, cache: ResponseCache, options: dict[str, Any] | None = None,
                 plugin: Mapping[str, str] | None = None):
        super().__init__(inner)
        self.cache = cache
        self.options = dict(options or {})
        self.plugin = dict(plugin or {})
        self.hits = 0
        self.misses = 0
        self._identity: dict[str, Any] | None = None
        self._counts = threading.Lock()

    @property
    def identity(self) -> dict[str, Any]:
        """The inner backend's identity (read once: a model-file digest reads the file)."""
        if self._identity is None:
            self._identity = self.inner.identity
        return self._identity

    def key(self, request: LLMRequest) -> str:
        return cache_key(self.name, self.model, request, self.identity, self.options, self.plugin)

    def generate(self, request: LLMRequest) -> LLMResponse:
        return self._serve([request], lambda asked: [self.inner.generate(asked[0])])[0]

    def generate_many(self, requests: list[LLMRequest]) -> list[LLMResponse]:
        """The k samples of one step: each from the cache when it holds it (keys differ by sample
        index), the others asked for together (:func:`~causalplan.llm.sampling.generate_many`)."""
        from .sampling import generate_many

        return self._serve(requests, lambda asked: generate_many(self.inner, asked))

    def _serve(self, requests: list[LLMRequest], ask: Callable[[list[LLMRequest]], list[LLMResponse]]) -> list[LLMResponse]:
        keys = [self.key(r) for r in requests]
        out: dict[int, LLMResponse] = {}
        t0 = time.perf_counter()
        while len(out) < len(keys):
            led: list[int] = []
            others: list[int] = []
            for i, key in enumerate(keys):
                if i in out:
                    continue
                stored = self.cache.get(key)
                if stored is None and self.cache.lead(key):
                    stored = self.cache.get(key)  # answered by the leader that just landed: not asked again
                    if stored is None:
                        led.append(i)
                        continue
                    self.cache.land(key)
                if stored is not None:
                    out[i] = self._hit(stored, t0, len(keys))
                    self.cache.log_call(key, out[i])
                else:
                    others.append(i)
            if led:
                try:
                    fresh = ask([requests[i] for i in led])
                    for i, response in zip(led, fresh, strict=True):
                        with self._counts:
                            self.misses += 1
                        if response.text.strip():
                            self.cache.put(keys[i], self.name, self.model, requests[i], response)
                        out[i] = response
                        self.cache.log_call(keys[i], response)
                finally:
                    for i in led:
                        self.cache.land(keys[i])
            for i in others:  # an identical request another caller is sending: its answer, when it lands
                left = remaining_s()
                if left is not None and left <= 0:
                    raise TransientBackendError("an identical request sent by another episode did not finish within this "
                                                "step's time budget")
                self.cache.wait_for(keys[i], MAX_FLIGHT_S if left is None else left)
        return [out[i] for i in range(len(keys))]

    def _hit(self, stored: LLMResponse, t0: float, n: int) -> LLMResponse:
        with self._counts:
            self.hits += 1
        response = stored.model_copy(update={"cache_hit": True, "cost_usd": 0.0,
                                             "latency_s": (time.perf_counter() - t0) / n})
        return response
