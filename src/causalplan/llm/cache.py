"""SQLite response cache: a rerun with the same seed is free and identical (STYLE: lmms-eval, inspect_ai).

The key is a SHA-256 over backend name, model, the backend's identity, messages, generation
settings and sample index (:func:`cache_key`). The identity is what else changes answers
(:func:`~causalplan.llm.backends.base.backend_identity`): for an HTTP backend the normalised
endpoint (``scheme://host:port/path``, credentials and query dropped), so a dead or another
server is never answered from this one's answers; for a GGUF model a digest of the file
(size, mtime, SHA-256 of its first and last MiB), so another file under the same name never
is. An empty answer is never stored. Every stored response keeps its token counts and
latency; every call through :class:`CachedBackend` (hit or miss) is also appended to the
``calls`` table.
The schema changes only through the named, append-only :data:`MIGRATIONS`.

Default location: ``$CAUSALPLAN_CACHE_DIR/llm_cache.sqlite``, else
``~/.cache/causalplan/llm_cache.sqlite``.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import sqlite3
import threading
import time
from pathlib import Path
from typing import Any

from .backends.base import LLMBackend, LLMRequest, LLMResponse, backend_identity, backend_max_tokens, backend_model, backend_name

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
]


def default_cache_path() -> Path:
    root = os.environ.get("CAUSALPLAN_CACHE_DIR")
    base = Path(root) if root else Path.home() / ".cache" / "causalplan"
    return base / "llm_cache.sqlite"


def cache_key(backend: str, model: str, request: LLMRequest, identity: dict[str, Any] | None = None) -> str:
    """SHA-256 of the canonical JSON of (backend, model, identity, messages, settings, sample index).

    ``identity`` (the backend's endpoint, model-file digest...) is left out of the JSON when
    empty. ``request.step`` is not part of the key: the messages determine it.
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
    return hashlib.sha256(json.dumps(payload, sort_keys=True, ensure_ascii=False).encode()).hexdigest()


class ResponseCache:
    """The SQLite store. Safe to share between threads of one process."""

    def __init__(self, path: str | os.PathLike[str] | None = None):
        self.path = Path(path) if path is not None else default_cache_path()
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._lock = threading.Lock()
        self._db = sqlite3.connect(str(self.path), check_same_thread=False, timeout=30)
        with contextlib.suppress(sqlite3.OperationalError):  # WAL: parallel experiment processes share the file
            self._db.execute("PRAGMA journal_mode=WAL")
        self._migrate()

    def _migrate(self) -> None:
        with self._lock, self._db:
            self._db.execute("CREATE TABLE IF NOT EXISTS _migrations (name TEXT PRIMARY KEY, applied_at REAL)")
            done = {r[0] for r in self._db.execute("SELECT name FROM _migrations")}
            for name, sql in MIGRATIONS:
                if name not in done:
                    self._db.execute(sql)
                    self._db.execute("INSERT INTO _migrations VALUES (?, ?)", (name, time.time()))

    def get(self, key: str) -> LLMResponse | None:
        with self._lock:
            row = self._db.execute("SELECT response FROM responses WHERE key = ?", (key,)).fetchone()
        return LLMResponse.model_validate_json(row[0]) if row else None

    def put(self, key: str, backend: str, model: str, request: LLMRequest, response: LLMResponse) -> None:
        with self._lock, self._db:
            self._db.execute(
                "INSERT OR REPLACE INTO responses VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                (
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
                ),
            )

    def log_call(self, key: str, response: LLMResponse) -> None:
        with self._lock, self._db:
            self._db.execute(
                "INSERT INTO calls (key, cache_hit, prompt_tokens, completion_tokens, cached_prompt_tokens,"
                " latency_s, at) VALUES (?, ?, ?, ?, ?, ?, ?)",
                (
                    key,
                    int(response.cache_hit),
                    response.prompt_tokens,
                    response.completion_tokens,
                    response.cached_prompt_tokens,
                    response.latency_s,
                    time.time(),
                ),
            )

    def __len__(self) -> int:
        with self._lock:
            return int(self._db.execute("SELECT COUNT(*) FROM responses").fetchone()[0])

    def close(self) -> None:
        with self._lock:
            self._db.close()


_OPEN: dict[Path, ResponseCache] = {}
_OPEN_LOCK = threading.Lock()


def open_cache(path: str | os.PathLike[str] | None = None) -> ResponseCache:
    """One :class:`ResponseCache` per file per process."""
    p = (Path(path) if path is not None else default_cache_path()).resolve()
    with _OPEN_LOCK:
        if p not in _OPEN:
            _OPEN[p] = ResponseCache(p)
        return _OPEN[p]


class CachedBackend:
    """Serves a request from the cache when it can, otherwise asks ``inner`` and stores the answer.

    A hit returns the stored response with ``cache_hit=True`` and ``latency_s`` of the
    lookup. An answer with no text is passed on but not stored. (``--no-cache`` does not wrap
    the backend in a cache at all: :func:`wrap_backend`.)
    """

    def __init__(self, inner: LLMBackend, cache: ResponseCache):
        self.inner = inner
        self.cache = cache
        self.name = backend_name(inner)
        self.model = backend_model(inner)
        self.default_constrained = bool(getattr(inner, "default_constrained", False))
        self.hits = 0
        self.misses = 0
        self._identity: dict[str, Any] | None = None

    @property
    def identity(self) -> dict[str, Any]:
        """The inner backend's identity (read once: a model-file digest reads the file)."""
        if self._identity is None:
            self._identity = backend_identity(self.inner)
        return self._identity

    @property
    def default_max_tokens(self) -> int:
        return backend_max_tokens(self.inner)

    def generate_many(self, requests: list[LLMRequest]) -> list[LLMResponse]:
        """The k samples of one step: each from the cache when it holds it (keys differ by sample
        index), the others asked for together (:func:`~causalplan.llm.sampling.generate_many`)."""
        from .sampling import generate_many

        keys = [cache_key(self.name, self.model, r, self.identity) for r in requests]
        t0 = time.perf_counter()
        stored = [self.cache.get(k) for k in keys]
        lookup = time.perf_counter() - t0
        missing = [i for i, s in enumerate(stored) if s is None]
        fresh = dict(zip(missing, generate_many(self.inner, [requests[i] for i in missing]), strict=True))
        out = []
        for i, (key, request) in enumerate(zip(keys, requests, strict=True)):
            hit = stored[i]
            if hit is not None:
                self.hits += 1
                response = hit.model_copy(update={"cache_hit": True, "latency_s": lookup / len(requests)})
            else:
                self.misses += 1
                response = fresh[i]
                if response.text.strip():
                    self.cache.put(key, self.name, self.model, request, response)
            self.cache.log_call(key, response)
            out.append(response)
        return out

    def generate(self, request: LLMRequest) -> LLMResponse:
        key = cache_key(self.name, self.model, request, self.identity)
        t0 = time.perf_counter()
        stored = self.cache.get(key)
        if stored is not None:
            self.hits += 1
            response = stored.model_copy(update={"cache_hit": True, "latency_s": time.perf_counter() - t0})
        else:
            self.misses += 1
            response = self.inner.generate(request)
            if response.text.strip():
                self.cache.put(key, self.name, self.model, request, response)
        self.cache.log_call(key, response)
        return response
