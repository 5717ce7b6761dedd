"""Retries and logging, wrapped around any backend (not built into each one)."""

from __future__ import annotations

import logging
import time
from collections.abc import Callable

from causalplan.errors import TransientBackendError

from .backends.base import LLMBackend, LLMRequest, LLMResponse, backend_model, backend_name

log = logging.getLogger("causalplan.llm")


class _Wrapper:
    def __init__(self, inner: LLMBackend):
        self.inner = inner
        self.name = backend_name(inner)
        self.model = backend_model(inner)
        self.default_constrained = bool(getattr(inner, "default_constrained", False))


class RetryingBackend(_Wrapper):
    """Retries :class:`TransientBackendError` with exponential backoff: delay = base · 2^k, capped."""

    def __init__(
        self,
        inner: LLMBackend,
        *,
        attempts: int = 5,
        base_delay_s: float = 1.0,
        max_delay_s: float = 30.0,
        sleep: Callable[[float], None] = time.sleep,
    ):
        super().__init__(inner)
        self.attempts = max(1, attempts)
        self.base_delay_s = base_delay_s
        self.max_delay_s = max_delay_s
        self.sleep = sleep

    def generate(self, request: LLMRequest) -> LLMResponse:
        for k in range(self.attempts):
            try:
                return self.inner.generate(request)
            except TransientBackendError as exc:
                if k == self.attempts - 1:
                    raise
                delay = min(self.max_delay_s, self.base_delay_s * 2**k)
                log.warning("%s/%s: %s; retry %d in %.1f s", self.name, self.model, exc, k + 1, delay)
                self.sleep(delay)
        raise AssertionError("unreachable")


class LoggingBackend(_Wrapper):
    """Logs each call (tokens, latency, cache hit) at DEBUG on the ``causalplan.llm`` logger."""

    def generate(self, request: LLMRequest) -> LLMResponse:
        response = self.inner.generate(request)
        log.debug(
            "%s/%s sample=%d prompt=%d (cached %s) completion=%d %.2fs%s",
            self.name,
            self.model,
            request.sample_index,
            response.prompt_tokens,
            response.cached_prompt_tokens,
            response.completion_tokens,
            response.latency_s,
            " [cache hit]" if response.cache_hit else "",
        )
        return response
