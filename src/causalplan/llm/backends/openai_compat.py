"""The OpenAI-compatible backend: the ``openai`` SDK against OpenAI or any base URL
(vLLM, Ollama, ``python -m llama_cpp.server``).

- Key from ``api_key`` or ``$OPENAI_API_KEY``; base URL from ``base_url`` or
  ``$OPENAI_BASE_URL``. A local base URL without a key gets a placeholder key.
- ``reasoning_effort`` (o-series): sent as is. For a reasoning model (``reasoning_effort``
  given, or a model named ``o1``/``o3``/``o4``…/``gpt-5``…) temperature and logprobs are not
  sent (those models reject them; β from logprobs then falls back to 0.7 with a warning),
  and ``max_tokens`` goes as ``max_completion_tokens``.
- Errors: a wrong key, a missing permission or an unknown model → :class:`BackendError`
  with what to do; rate limits, 5xx, timeouts and lost connections →
  :class:`TransientBackendError` (retried with backoff by
  :class:`~causalplan.llm.wrappers.RetryingBackend`; the SDK's own retries are off).
- Constrained answers: ``response_format={"type": "json_schema", ...}`` first; a server
  that rejects it (llama-cpp-python's server answers HTTP 500 "Input should be 'text' or
  'json_object'") is retried with llama.cpp's ``{"type": "json_object", "schema": ...}``,
  then plain ``json_object``, then no response format; the first mode that works is kept
  for later calls.
"""

from __future__ import annotations

import os
import re
import time
from typing import Any

from causalplan.errors import BackendError, TransientBackendError

from .base import LLMRequest, LLMResponse

#: Response-format modes, most specific first.
MODES = ("json_schema", "json_object_schema", "json_object", "none")

_FORMAT_WORDS = ("response_format", "json_schema", "json_object", "schema")

_REASONING_MODEL = re.compile(r"^(o\d|gpt-5)", re.IGNORECASE)


def is_reasoning_model(model: str) -> bool:
    """OpenAI's reasoning models (o1, o3-mini, o4-mini, gpt-5...), which take no temperature or logprobs."""
    return bool(_REASONING_MODEL.match(model.rsplit("/", 1)[-1]))


def _openai() -> Any:
    try:
        import openai
    except ImportError:
        raise BackendError("the OpenAI-compatible backend needs the openai SDK; pip install 'causalplan[openai]'") from None
    return openai


def _response_format(mode: str, schema: dict[str, Any]) -> dict[str, Any] | None:
    if mode == "json_schema":
        return {"type": "json_schema", "json_schema": {"name": "answer", "schema": schema, "strict": False}}
    if mode == "json_object_schema":
        return {"type": "json_object", "schema": schema}
    if mode == "json_object":
        return {"type": "json_object"}
    return None


class OpenAICompatBackend:
    """Chat completions over HTTP with the ``openai`` SDK."""

    name = "openai"
    default_constrained = False

    def __init__(
        self,
        model: str,
        *,
        base_url: str | None = None,
        api_key: str | None = None,
        timeout_s: float = 120.0,
        reasoning_effort: str | None = None,
        top_logprobs: int = 1,
        client: Any = None,
    ):
        if not model:
            raise BackendError("openai backend: name a model, e.g. 'openai:gpt-4o'")
        self.model = model
        self.base_url = base_url or os.environ.get("OPENAI_BASE_URL") or None
        self.reasoning_effort = reasoning_effort
        self.top_logprobs = top_logprobs
        self._mode_index = 0
        if client is None:
            openai = _openai()
            key = api_key or os.environ.get("OPENAI_API_KEY")
            if not key:
                if self.base_url is None:
                    raise BackendError("openai backend: no API key; set OPENAI_API_KEY (or pass base_url for a local server)")
                key = "not-needed"
            client = openai.OpenAI(api_key=key, base_url=self.base_url, timeout=timeout_s, max_retries=0)
        self.client = client

    @property
    def where(self) -> str:
        return self.base_url or "api.openai.com"

    def _kwargs(self, request: LLMRequest, mode: str) -> dict[str, Any]:
        s = request.settings
        kwargs: dict[str, Any] = {"model": self.model, "messages": [m.model_dump() for m in request.messages]}
        effort = s.reasoning_effort or self.reasoning_effort
        if effort or is_reasoning_model(self.model):
            if effort:
                kwargs["reasoning_effort"] = effort
            if s.max_tokens:
                kwargs["max_completion_tokens"] = s.max_tokens
        else:
            if s.temperature is not None:
                kwargs["temperature"] = s.temperature
            if s.max_tokens:
                kwargs["max_tokens"] = s.max_tokens
            if s.logprobs:
                kwargs["logprobs"] = True
                kwargs["top_logprobs"] = self.top_logprobs
        if s.seed is not None:
            kwargs["seed"] = s.seed
        if s.response_schema is not None:
            fmt = _response_format(mode, s.response_schema)
            if fmt is not None:
                kwargs["response_format"] = fmt
        return kwargs

    def generate(self, request: LLMRequest) -> LLMResponse:
        openai = _openai()
        while True:
            mode = MODES[self._mode_index] if request.settings.response_schema is not None else "none"
            t0 = time.perf_counter()
            try:
                out = self.client.chat.completions.create(**self._kwargs(request, mode))
            except openai.AuthenticationError as exc:
                raise BackendError(f"{self.where}: the API key was refused ({exc}); check OPENAI_API_KEY") from None
            except openai.PermissionDeniedError as exc:
                raise BackendError(f"{self.where}: no access to model {self.model!r} ({exc})") from None
            except openai.NotFoundError as exc:
                raise BackendError(
                    f"{self.where}: unknown model {self.model!r} or wrong base URL ({exc}); "
                    "check the model name (e.g. openai:gpt-4o) and base_url"
                ) from None
            except openai.RateLimitError as exc:
                raise TransientBackendError(f"{self.where}: rate limited ({exc})") from None
            except (openai.APITimeoutError, openai.APIConnectionError) as exc:
                raise TransientBackendError(f"{self.where}: {type(exc).__name__}: {exc}") from None
            except openai.APIStatusError as exc:
                if mode != "none" and _is_format_rejection(exc):
                    self._mode_index += 1  # fall back to the next response format and ask again
                    continue
                if exc.status_code >= 500 or exc.status_code == 408:
                    raise TransientBackendError(f"{self.where}: server error {exc.status_code} ({exc})") from None
                raise BackendError(f"{self.where}: request rejected ({exc.status_code}): {exc}") from None
            latency = time.perf_counter() - t0
            return _response(out, mode, latency, request.settings.logprobs, self.model)


def _is_format_rejection(exc: Any) -> bool:
    if exc.status_code not in (400, 422, 500):
        return False
    text = f"{exc} {getattr(exc, 'body', '')}".lower()
    return any(w in text for w in _FORMAT_WORDS)


def _response(out: Any, mode: str, latency: float, want_logprobs: bool, model: str) -> LLMResponse:
    choice = out.choices[0]
    usage = getattr(out, "usage", None)
    cached = None
    details = getattr(usage, "prompt_tokens_details", None) if usage is not None else None
    if details is not None and getattr(details, "cached_tokens", None) is not None:
        cached = int(details.cached_tokens)
    logprobs = None
    if want_logprobs and getattr(choice, "logprobs", None) is not None:
        content = getattr(choice.logprobs, "content", None) or []
        logprobs = tuple(float(t.logprob) for t in content if getattr(t, "logprob", None) is not None)
    return LLMResponse(
        text=choice.message.content or "",
        model=getattr(out, "model", None) or model,
        prompt_tokens=int(getattr(usage, "prompt_tokens", 0) or 0),
        completion_tokens=int(getattr(usage, "completion_tokens", 0) or 0),
        cached_prompt_tokens=cached,
        latency_s=latency,
        token_logprobs=logprobs or None,
        finish_reason=getattr(choice, "finish_reason", None),
        response_format=mode,
    )
