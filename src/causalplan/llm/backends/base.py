"""The LLM backend interface: one required method, ``generate(request) -> response``.

Backends (embedded llama.cpp, OpenAI-compatible HTTP, scripted) implement only
:meth:`LLMBackend.generate`. Retries, caching and logging are wrappers around a backend
(:mod:`causalplan.llm.wrappers`, :mod:`causalplan.llm.cache`), not part of each one.

Requests and responses cross a boundary (they are cached and stored), so they are
pydantic models; both are frozen.
"""

from __future__ import annotations

import contextlib
import math
import time
from collections.abc import Iterator
from contextvars import ContextVar
from typing import Any, Literal, Protocol, runtime_checkable

from pydantic import BaseModel, ConfigDict, Field

#: The answer token limit a backend applies when the planner option ``max_tokens`` is None.
DEFAULT_MAX_TOKENS = 160

#: The same for reasoning models (o-series, gpt-5), where the limit is sent as
#: ``max_completion_tokens`` and covers the hidden reasoning tokens too: OpenAI's reasoning
#: guide advises reserving at least 25,000 tokens for reasoning and output, and a smaller cap
#: returns an empty answer cut at the limit (an error, see the OpenAI-compatible backend).
DEFAULT_REASONING_MAX_TOKENS = 25_000

#: The sampling temperature sent when none is given (planner option and elicitation ``temperature``).
DEFAULT_TEMPERATURE = 0.7

#: Seconds one HTTP request to an OpenAI-compatible endpoint may take (backend option ``timeout_s``).
DEFAULT_REQUEST_TIMEOUT_S = 120.0


class Message(BaseModel):
    """One chat message."""

    model_config = ConfigDict(frozen=True)

    role: Literal["system", "user", "assistant"]
    content: str


class GenerationSettings(BaseModel):
    """How to generate: part of the cache key, so two different settings never share an answer.

    ``response_schema`` is the JSON schema of the answer for constrained decoding, or None
    for a free answer. ``logprobs`` asks for per-token log-probabilities (β from logprobs).
    ``seed`` makes a sampling backend repeatable; planners derive it from the sample index.
    """

    model_config = ConfigDict(frozen=True)

    temperature: float | None = DEFAULT_TEMPERATURE
    max_tokens: int | None = None
    logprobs: bool = False
    response_schema: dict[str, Any] | None = None
    reasoning_effort: str | None = None
    seed: int | None = None


class LLMRequest(BaseModel):
    """A chat completion request. ``sample_index`` tells repeated samples of one prompt apart.

    ``step`` is the 0-based step of the episode the request is for (scripted answers are
    addressed by it). It is determined by the messages, so the response cache leaves it out.
    """

    model_config = ConfigDict(frozen=True)

    messages: tuple[Message, ...]
    settings: GenerationSettings = Field(default_factory=GenerationSettings)
    sample_index: int = 0
    step: int = Field(default=0, ge=0)


class LLMResponse(BaseModel):
    """What a backend returned, with its cost.

    ``cached_prompt_tokens``: prompt tokens served from a KV/prompt cache rather than
    evaluated (None if the backend cannot tell). ``token_logprobs``: natural-log
    probabilities of the generated tokens, when asked for. ``response_format``: how the
    answer was constrained (``json_schema``, ``json_object_schema``, ``json_object``, ``none``).
    ``cache_hit`` is set by the response cache.
    """

    model_config = ConfigDict(frozen=True)

    text: str
    model: str = ""
    prompt_tokens: int = 0
    completion_tokens: int = 0
    cached_prompt_tokens: int | None = None
    latency_s: float = 0.0
    token_logprobs: tuple[float, ...] | None = None
    finish_reason: str | None = None
    response_format: str = "none"
    cache_hit: bool = False

    @property
    def mean_token_probability(self) -> float | None:
        """β from logprobs: (1/T) Σ_t exp(log p_t) over the T answer tokens (paper §4.2), or None."""
        if not self.token_logprobs:
            return None
        return sum(math.exp(lp) for lp in self.token_logprobs) / len(self.token_logprobs)


@runtime_checkable
class LLMBackend(Protocol):
    """A chat model. Optional attributes read with ``getattr``: ``name`` (backend kind),
    ``model`` (model id), ``default_constrained`` (use schema-constrained decoding unless told)."""

    def generate(self, request: LLMRequest) -> LLMResponse:
        """Answer one request. Raise :class:`~causalplan.errors.BackendError` for failures a retry
        will not fix and :class:`TransientBackendError` for those it may."""
        ...


def backend_name(backend: object) -> str:
    return str(getattr(backend, "name", type(backend).__name__))


def backend_model(backend: object) -> str:
    return str(getattr(backend, "model", ""))


def backend_identity(backend: object) -> dict[str, Any]:
    """What else identifies a backend's answers beside name and model (the response cache keys
    on it): the normalised endpoint of an HTTP backend, the digest of a GGUF file... Backends
    expose it as an ``identity`` property (a JSON-ready dict, no secrets); wrappers pass it on."""
    identity = getattr(backend, "identity", None)
    return dict(identity) if isinstance(identity, dict) else {}


def backend_max_tokens(backend: object) -> int:
    """The answer token limit a backend applies when a request sets none (``default_max_tokens``)."""
    value = getattr(backend, "default_max_tokens", None)
    return int(value) if isinstance(value, int) and value > 0 else DEFAULT_MAX_TOKENS


# ----- the time budget of one step ---------------------------------------------------------
_DEADLINE: ContextVar[float | None] = ContextVar("causalplan_llm_deadline", default=None)


@contextlib.contextmanager
def step_deadline(seconds: float | None) -> Iterator[None]:
    """Within this block, :func:`remaining_s` counts down from ``seconds`` (the earlier of this
    and an enclosing deadline). :class:`~causalplan.llm.wrappers.RetryingBackend` sets it for
    each request; HTTP backends cap each attempt's timeout by it."""
    if seconds is None:
        yield
        return
    end = time.monotonic() + seconds
    outer = _DEADLINE.get()
    token = _DEADLINE.set(end if outer is None else min(outer, end))
    try:
        yield
    finally:
        _DEADLINE.reset(token)


def remaining_s() -> float | None:
    """Seconds left of the current step's budget (None outside :func:`step_deadline`)."""
    end = _DEADLINE.get()
    return None if end is None else end - time.monotonic()
