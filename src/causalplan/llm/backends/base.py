"""The LLM backend interface: one required method, ``generate(request) -> response``.

Backends (embedded llama.cpp, OpenAI-compatible HTTP, scripted) implement only
:meth:`LLMBackend.generate`. Retries, caching and logging are wrappers around a backend
(:mod:`causalplan.llm.wrappers`, :mod:`causalplan.llm.cache`), not part of each one.

Requests and responses cross a boundary (they are cached and stored), so they are
pydantic models; both are frozen.
"""

from __future__ import annotations

import math
from typing import Any, Literal, Protocol, runtime_checkable

from pydantic import BaseModel, ConfigDict, Field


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

    temperature: float | None = 0.7
    max_tokens: int | None = None
    logprobs: bool = False
    response_schema: dict[str, Any] | None = None
    reasoning_effort: str | None = None
    seed: int | None = None


class LLMRequest(BaseModel):
    """A chat completion request. ``sample_index`` tells repeated samples of one prompt apart."""

    model_config = ConfigDict(frozen=True)

    messages: tuple[Message, ...]
    settings: GenerationSettings = Field(default_factory=GenerationSettings)
    sample_index: int = 0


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
