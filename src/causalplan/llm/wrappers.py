"""Retries and logging, wrapped around any backend (not built into each one)."""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Sequence
from typing import Any, TypeVar

from causalplan.errors import BackendError, StepTimeoutError, TransientBackendError
from causalplan.redact import install_log_filter, redact
from causalplan.untrusted import printable

from .backends.base import Backend, CandidateScores, Capabilities, LLMBackend, LLMRequest, LLMResponse, Message, step_deadline

log = logging.getLogger("causalplan.llm")
_T = TypeVar("_T")

#: The longest wait a server's ``Retry-After`` may impose on one retry.
MAX_RETRY_AFTER_S = 60.0

#: The total time one step's request may take across all attempts (planner option ``step_timeout_s``).
DEFAULT_STEP_TIMEOUT_S = 300.0


class Wrapper(Backend):
    """A backend around another: name, model, capabilities, identity and scoring are the inner one's."""

    def __init__(self, inner: LLMBackend):
        self.inner = inner
        self.name = inner.name
        self.model = inner.model

    @property
    def capabilities(self) -> Capabilities:
        return self.inner.capabilities

    @property
    def identity(self) -> dict[str, Any]:
        return self.inner.identity

    def score_candidates(self, messages: Sequence[Message], texts: Sequence[str]) -> CandidateScores:
        return self.inner.score_candidates(messages, texts)


class RetryingBackend(Wrapper):
    """Retries :class:`TransientBackendError`, within a time budget per request.

    The wait before retry k (0-based) is the server's ``Retry-After`` when it sent one
    (capped at ``max_retry_after_s``, 60 s), else ``base_delay_s · 2^k`` capped at
    ``max_delay_s``. ``step_timeout_s`` bounds the whole request — every attempt and every
    wait: each attempt's HTTP timeout is capped by what is left (:func:`~.backends.base.step_deadline`),
    a wait that would overrun it is not started, and when it is spent
    :class:`~causalplan.errors.StepTimeoutError` stops the run. When the attempts run out, one
    :class:`~causalplan.errors.BackendError` says how many were made and what the last fault was.
    """

    def __init__(
        self,
        inner: LLMBackend,
        *,
        attempts: int = 5,
        base_delay_s: float = 1.0,
        max_delay_s: float = 30.0,
        max_retry_after_s: float = MAX_RETRY_AFTER_S,
        sleep: Callable[[float], None] = time.sleep,
        step_timeout_s: float | None = DEFAULT_STEP_TIMEOUT_S,
    ):
        super().__init__(inner)
        if step_timeout_s is not None and not step_timeout_s > 0:
            raise BackendError(f"step_timeout_s must be > 0, got {step_timeout_s}")
        self.step_timeout_s = step_timeout_s
        self.attempts = max(1, attempts)
        self.base_delay_s = base_delay_s
        self.max_delay_s = max_delay_s
        self.max_retry_after_s = max_retry_after_s
        self.sleep = sleep
        install_log_filter()

    def delay(self, k: int, exc: TransientBackendError) -> float:
        """The wait before retry ``k`` after ``exc``."""
        asked = getattr(exc, "retry_after_s", None)
        if asked is not None:
            return max(0.0, min(self.max_retry_after_s, float(asked)))
        return min(self.max_delay_s, self.base_delay_s * 2**k)

    def generate(self, request: LLMRequest) -> LLMResponse:
        return self._retried(lambda: [self.inner.generate(request)])[0]

    def generate_many(self, requests: list[LLMRequest]) -> list[LLMResponse]:
        """The k samples of one step (:func:`~causalplan.llm.sampling.generate_many`), retried together."""
        from .sampling import generate_many

        return self._retried(lambda: generate_many(self.inner, requests))

    def _retried(self, call: Callable[[], list[LLMResponse]]) -> list[LLMResponse]:
        """``call()``'s answers, each stamped with the attempts made and how many of them the server refused
        with HTTP 429 (``LLMResponse.attempts``, ``rate_limited``)."""
        start = time.monotonic()
        budget = self.step_timeout_s
        who = f"{self.name}/{self.model}" if self.model else self.name
        limited = 0
        with step_deadline(budget):
            for k in range(self.attempts):
                try:
                    return [r.model_copy(update={"attempts": k + 1, "rate_limited": limited}) for r in call()]
                except TransientBackendError as exc:
                    limited += int(getattr(exc, "rate_limited", False))
                    elapsed = time.monotonic() - start
                    last = redact(exc)
                    if budget is not None and elapsed >= budget - 0.05:
                        raise self._timeout(who, budget, elapsed, k + 1, last) from None
                    if k == self.attempts - 1:
                        raise BackendError(f"{who}: gave up after {k + 1} attempts in {elapsed:.1f} s: {last}") from None
                    delay = self.delay(k, exc)
                    if budget is not None and elapsed + delay >= budget:
                        raise self._timeout(who, budget, elapsed, k + 1, last, waiting=delay) from None
                    # a 429 is the endpoint's limiter's business (it says so once a round); other faults, each time
                    log.log(logging.INFO if getattr(exc, "rate_limited", False) else logging.WARNING,
                            "%s: %s; retry %d in %.1f s", printable(who), printable(last), k + 1, delay)
                    self.sleep(delay)
        raise AssertionError("unreachable")

    @staticmethod
    def _timeout(
        who: str, budget: float, elapsed: float, attempts: int, last: str, waiting: float | None = None
    ) -> StepTimeoutError:
        wait = f" (the next wait, {waiting:.0f} s, would overrun it)" if waiting is not None else ""
        return StepTimeoutError(
            f"{who}: one step's LLM request took {elapsed:.1f} s over {attempts} attempt(s), more than "
            f"step_timeout_s={budget:g}{wait}; last fault: {last}"
        )


#: The planner option that allows β = 0.7 for a step whose answer has no usable logprobs.
LOGPROBS_FALLBACK_OPTION = "logprobs_fallback"


class LogprobsRequired(Wrapper):
    """``beta: logprobs`` without ``logprobs_fallback``: an answer that asked for token log-probabilities
    and has none usable (missing, or not numbers) is a :class:`TransientBackendError` — retried, never
    cached, stored or scored — and, once the attempts are spent, an error naming the option."""

    def generate(self, request: LLMRequest) -> LLMResponse:
        return self._check(request, self.inner.generate(request))

    def generate_many(self, requests: list[LLMRequest]) -> list[LLMResponse]:
        from .sampling import generate_many

        responses = generate_many(self.inner, requests)
        for request, response in zip(requests, responses, strict=True):
            self._check(request, response)
        return responses

    def _check(self, request: LLMRequest, response: LLMResponse) -> LLMResponse:
        if request.settings.logprobs and response.mean_token_probability is None:
            raise TransientBackendError(
                "the answer has no usable token log-probabilities, which beta: logprobs needs (planner option "
                f"{LOGPROBS_FALLBACK_OPTION}: true takes beta = 0.7 for such a step instead)"
            )
        return response


class LoggingBackend(Wrapper):
    """Logs each call (tokens, latency, cache hit) at DEBUG on the ``causalplan.llm`` logger."""

    def generate_many(self, requests: list[LLMRequest]) -> list[LLMResponse]:
        """The k samples of one step (:func:`~causalplan.llm.sampling.generate_many`), each logged."""
        from .sampling import generate_many

        responses = generate_many(self.inner, requests)
        for request, response in zip(requests, responses, strict=True):
            self._log(request, response)
        return responses

    def generate(self, request: LLMRequest) -> LLMResponse:
        return self._log(request, self.inner.generate(request))

    def _log(self, request: LLMRequest, response: LLMResponse) -> LLMResponse:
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
