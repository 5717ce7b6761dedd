"""The LLM backend interface (:class:`LLMBackend`): one method to write, ``generate(request) -> response``.

Backends (embedded llama.cpp, OpenAI-compatible HTTP, scripted, plugins) subclass :class:`Backend`
and write :meth:`~LLMBackend.generate`; everything else the planners use is a typed member of the
protocol with a default there — ``name``, ``model``, :class:`Capabilities` (constrained answers by
default, the answer token limit, scoring), ``identity`` (what identifies the model beyond its name,
for the response cache), ``generate_many`` (the k samples of a step), ``score_candidates``. A
backend object that does not subclass :class:`Backend` is adapted once (:func:`as_backend`).
Retries, caching and logging are wrappers around a backend (:mod:`causalplan.llm.wrappers`,
:mod:`causalplan.llm.cache`), not part of each one.

Requests and responses cross a boundary (they are cached and stored), so they are
pydantic models; both are frozen.
"""

from __future__ import annotations

import contextlib
import math
import time
from collections.abc import Iterator, Sequence
from contextvars import ContextVar
from dataclasses import dataclass
from typing import Any, Literal, Protocol, runtime_checkable

from pydantic import BaseModel, ConfigDict, Field, field_validator

from causalplan.errors import BackendError, ConfigError
from causalplan.untrusted import valid_text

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
    evaluated (None if the backend cannot tell). ``reasoning_tokens``: the hidden reasoning a
    reasoning model spent, part of ``completion_tokens`` (None if the server does not say).
    ``usage_estimated``: the server reported no usable token counts, so they were counted from
    the request and the answer (:mod:`causalplan.llm.tokens`). ``model`` and ``system_fingerprint``:
    what the server says answered. ``token_logprobs``: natural-log probabilities of the generated
    tokens, when asked for. ``response_format``: how the answer was constrained (``json_schema``,
    ``json_object_schema``, ``json_object``, ``none``).

    Set by the wrappers, not the backend: ``cache_hit`` (the response cache: the answer was stored,
    or another caller's identical request was answered meanwhile — nothing was paid for it),
    ``cost_usd`` (the spend meter: USD this request cost; 0 for a hit or a free backend, None with
    no price known) and ``attempts`` / ``rate_limited`` (the retrier: attempts made, and how many of
    them the server refused with HTTP 429).
    """

    model_config = ConfigDict(frozen=True)

    text: str
    model: str = ""
    prompt_tokens: int = 0
    completion_tokens: int = 0
    cached_prompt_tokens: int | None = None
    reasoning_tokens: int | None = None
    usage_estimated: bool = False
    system_fingerprint: str | None = None
    latency_s: float = 0.0
    token_logprobs: tuple[float, ...] | None = None
    finish_reason: str | None = None
    response_format: str = "none"
    cache_hit: bool = False
    cost_usd: float | None = None
    attempts: int = 1
    rate_limited: int = 0

    @field_validator("text", "model", "system_fingerprint", "finish_reason")
    @classmethod
    def _valid_text(cls, value: str | None) -> str | None:
        """Whatever the backend, its text is valid Unicode (a lone surrogate becomes U+FFFD): it can be cached,
        stored and printed."""
        return valid_text(value) if isinstance(value, str) else value

    @property
    def mean_token_probability(self) -> float | None:
        """β from logprobs: (1/T) Σ_t exp(log p_t) over the T answer tokens (paper §4.2), or None."""
        if not self.token_logprobs:
            return None
        return sum(math.exp(lp) for lp in self.token_logprobs) / len(self.token_logprobs)


@dataclass(frozen=True)
class CandidateScores:
    """The log-likelihood of each candidate answer text given the prompt, and what scoring cost.

    ``prompt_tokens``: the prompt's; ``cached_prompt_tokens``: those served from the KV cache of
    the previous call; ``evaluated_tokens``: every token decoded (prompt tail + candidates)."""

    logliks: tuple[float, ...]
    prompt_tokens: int = 0
    cached_prompt_tokens: int = 0
    evaluated_tokens: int = 0
    latency_s: float = 0.0


@dataclass(frozen=True)
class Capabilities:
    """What a backend does beyond answering a request, declared (the planners and wrappers read it).

    constrained  its answers follow the request's JSON schema unless the planner says otherwise
                 (planner option ``constrained: null``: on for the embedded model)
    max_tokens   the answer token limit it applies when a request sets none (``max_tokens: null``)
    scoring      :meth:`LLMBackend.score_candidates` works (planner option ``policy: score``)
    """

    constrained: bool = False
    max_tokens: int = DEFAULT_MAX_TOKENS
    scoring: bool = False


@runtime_checkable
class LLMBackend(Protocol):
    """A chat model, as the planners, the wrappers and the response cache use it.

    Write :meth:`generate`; subclass :class:`Backend` for the defaults of the rest."""

    @property
    def name(self) -> str:
        """The backend kind (``embedded``, ``openai``, a plugin's name): part of the cache key and the stored settings."""
        ...

    @property
    def model(self) -> str:
        """The model id (a file name, ``gpt-4o``): part of the cache key and the stored settings."""
        ...

    @property
    def capabilities(self) -> Capabilities:
        """What it does beyond ``generate``."""
        ...

    @property
    def identity(self) -> dict[str, Any]:
        """What identifies its answers beyond name, model and its declared options (the response cache keys
        on it): the endpoint it resolved (a default from the environment), a model file's digest…; JSON-ready,
        no secrets; ``{}`` when the options say it all."""
        ...

    def generate(self, request: LLMRequest) -> LLMResponse:
        """Answer one request. Raise :class:`~causalplan.errors.BackendError` for failures a retry
        will not fix and :class:`TransientBackendError` for those it may."""
        ...

    def generate_many(self, requests: list[LLMRequest]) -> list[LLMResponse]:
        """The answers to the k samples of one step, in order (one ``n = k`` request, or one call each…)."""
        ...

    def score_candidates(self, messages: Sequence[Message], texts: Sequence[str]) -> CandidateScores:
        """The log-likelihood of each text as the answer to ``messages`` (``capabilities.scoring``)."""
        ...


class Backend:
    """Base of a backend: write :meth:`generate`, override what else it can do (see :class:`LLMBackend`)."""

    name: str = "backend"
    model: str = ""

    @property
    def capabilities(self) -> Capabilities:
        return Capabilities()

    @property
    def identity(self) -> dict[str, Any]:
        return {}

    def generate(self, request: LLMRequest) -> LLMResponse:
        raise NotImplementedError(f"{type(self).__name__}.generate")

    def generate_many(self, requests: list[LLMRequest]) -> list[LLMResponse]:
        """One after the other (a backend that can answer them together overrides this)."""
        return [self.generate(r) for r in requests]

    def score_candidates(self, messages: Sequence[Message], texts: Sequence[str]) -> CandidateScores:
        raise BackendError(f"the {self.name} backend cannot score candidate actions")


class _Adapted(Backend):
    """A backend object that does not subclass :class:`Backend`, with the members it lacks defaulted. This is
    the one place an object's members are probed: an object without ``capabilities`` is read as the
    attributes it had before they were declared (``default_constrained``, ``default_max_tokens``, a
    ``score_candidates`` method)."""

    def __init__(self, inner: Any):
        self.inner = inner
        self.name = str(getattr(inner, "name", type(inner).__name__))
        self.model = str(getattr(inner, "model", ""))
        caps = getattr(inner, "capabilities", None)
        if not isinstance(caps, Capabilities):  # an object written before capabilities were declared
            limit = getattr(inner, "default_max_tokens", None)
            caps = Capabilities(
                constrained=bool(getattr(inner, "default_constrained", False)),
                max_tokens=limit if isinstance(limit, int) and limit > 0 else DEFAULT_MAX_TOKENS,
                scoring=callable(getattr(inner, "score_candidates", None)),
            )
        self._capabilities = caps
        identity = getattr(inner, "identity", None)
        self._identity = dict(identity) if isinstance(identity, dict) else {}

    @property
    def capabilities(self) -> Capabilities:
        return self._capabilities

    @property
    def identity(self) -> dict[str, Any]:
        return self._identity

    def generate(self, request: LLMRequest) -> LLMResponse:
        response: LLMResponse = self.inner.generate(request)
        return response

    def generate_many(self, requests: list[LLMRequest]) -> list[LLMResponse]:
        many = getattr(self.inner, "generate_many", None)
        return list(many(requests)) if callable(many) else super().generate_many(requests)

    def score_candidates(self, messages: Sequence[Message], texts: Sequence[str]) -> CandidateScores:
        if not self._capabilities.scoring:
            return super().score_candidates(messages, texts)
        scores: CandidateScores = self.inner.score_candidates(messages, texts)
        return scores


def as_backend(obj: object) -> LLMBackend:
    """``obj`` as a full :class:`LLMBackend`: a :class:`Backend` as it is, any other object with a
    ``generate`` method adapted once (the members it lacks get :class:`Backend`'s defaults)."""
    if isinstance(obj, Backend):
        return obj
    if not callable(getattr(obj, "generate", None)):
        raise ConfigError(f"not an LLM backend (no generate method): {obj!r}")
    return _Adapted(obj)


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


_PLANNING_ONLY: ContextVar[bool] = ContextVar("causalplan_planning_only", default=False)


@contextlib.contextmanager
def planning_only() -> Iterator[None]:
    """Backends built in this context are never asked anything (``causalplan experiment plan`` builds the
    planners to read their requests and cache keys, then answers them from the response cache only): a
    backend that needs a credential only to send (an API key) is built without one."""
    token = _PLANNING_ONLY.set(True)
    try:
        yield
    finally:
        _PLANNING_ONLY.reset(token)


def is_planning_only() -> bool:
    """Whether backends are being built for :func:`planning_only`."""
    return _PLANNING_ONLY.get()
