"""The standard wrapper stack around a backend; backends by spec are in :mod:`.backends.registry`.

``resolve_backend``, ``DEFAULT_SPEC`` and ``BACKEND_SPECS`` are re-exported from there.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from .backends.base import LLMBackend, as_backend
from .backends.registry import BACKEND_SPECS, DEFAULT_SPEC, ResolvedBackend, resolve_backend, resolve_spec
from .cache import CachedBackend, open_cache
from .wrappers import DEFAULT_STEP_TIMEOUT_S, LoggingBackend, LogprobsRequired, RetryingBackend

__all__ = ["BACKEND_SPECS", "DEFAULT_SPEC", "ResolvedBackend", "resolve_backend", "resolve_spec", "spec_of", "wrap_backend"]


def wrap_backend(
    backend: LLMBackend,
    *,
    cache: bool = True,
    cache_path: str | Path | None = None,
    retries: int = 5,
    step_timeout_s: float | None = DEFAULT_STEP_TIMEOUT_S,
    require_logprobs: bool = False,
    key_options: dict[str, Any] | None = None,
) -> LLMBackend:
    """The standard stack: logging ∘ cache ∘ retries ∘ backend (a cache hit skips the retries).

    ``step_timeout_s`` bounds the total time one request may spend across its retries (None: no bound).
    ``require_logprobs`` (``beta: logprobs`` without ``logprobs_fallback``): an answer without usable
    logprobs is a fault, under the retries (:class:`~causalplan.llm.wrappers.LogprobsRequired`).
    ``key_options``: the backend's options the cache keys on (:meth:`ResolvedBackend.cache_options`).
    """
    backend = as_backend(backend)
    inner: LLMBackend = LogprobsRequired(backend) if require_logprobs else backend
    if retries > 1 or step_timeout_s is not None:
        inner = RetryingBackend(inner, attempts=retries, step_timeout_s=step_timeout_s)
    if cache:
        inner = CachedBackend(inner, open_cache(cache_path), key_options)
    return LoggingBackend(inner)


def spec_of(backend: LLMBackend) -> str:
    """A readable spec of a backend object, for settings."""
    return f"{backend.name}:{backend.model}" if backend.model else backend.name
