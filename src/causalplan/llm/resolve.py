"""The standard wrapper stack around a backend; backends by spec are in :mod:`.backends.registry`.

``resolve_backend``, ``DEFAULT_SPEC`` and ``BACKEND_SPECS`` are re-exported from there.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from .backends.base import LLMBackend, as_backend
from .backends.registry import BACKEND_SPECS, DEFAULT_SPEC, ResolvedBackend, resolve_backend, resolve_spec
from .cache import CachedBackend, open_cache
from .meter import MeteredBackend
from .ratelimit import RateLimitedBackend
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
    key_plugin: dict[str, str] | None = None,
) -> LLMBackend:
    """The standard stack, outermost first: logging ∘ retries ∘ cache ∘ spend meter ∘ endpoint rate limit ∘
    backend. Each attempt of a retried request looks in the cache first (an identical request another episode
    sent meanwhile is not paid again) and waits for an identical one in flight; only what reaches the meter
    is sent and paid (:mod:`causalplan.llm.meter`), within the endpoint's concurrency and rate limits
    (:mod:`causalplan.llm.ratelimit`: HTTP backends, whose identity names an endpoint).

    ``step_timeout_s`` bounds the total time one request may spend across its retries (None: no bound).
    ``require_logprobs`` (``beta: logprobs`` without ``logprobs_fallback``): an answer without usable
    logprobs is a fault, under the retries and the cache (:class:`~causalplan.llm.wrappers.LogprobsRequired`).
    ``key_options``: the backend's options the cache keys on (:meth:`ResolvedBackend.cache_options`);
    ``key_plugin``: the plugin that provides it, which the cache keys on too (:meth:`ResolvedBackend.cache_plugin`).
    """
    backend = as_backend(backend)
    inner: LLMBackend = LogprobsRequired(backend) if require_logprobs else backend
    endpoint = backend.identity.get("endpoint")
    if isinstance(endpoint, str) and endpoint:
        inner = RateLimitedBackend(inner, endpoint)
    metered = MeteredBackend(inner)
    inner = metered
    if cache:
        inner = CachedBackend(metered, open_cache(cache_path), key_options, key_plugin)
        metered.key_of = inner.key  # the ledger records each paid request by its cache key
    if retries > 1 or step_timeout_s is not None:
        inner = RetryingBackend(inner, attempts=retries, step_timeout_s=step_timeout_s)
    return LoggingBackend(inner)


def spec_of(backend: LLMBackend) -> str:
    """A readable spec of a backend object, for settings."""
    return f"{backend.name}:{backend.model}" if backend.model else backend.name
