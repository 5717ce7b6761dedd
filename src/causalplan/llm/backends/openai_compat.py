"""The OpenAI-compatible backend: the ``openai`` SDK against OpenAI or any base URL
(vLLM, Ollama, ``python -m llama_cpp.server``).

- Key from ``api_key`` or ``$OPENAI_API_KEY``; base URL from ``base_url`` or
  ``$OPENAI_BASE_URL``. A local base URL without a key gets a placeholder key. A backend built only to plan
  (:func:`~.base.planning_only`: ``experiment plan`` sends nothing) needs no key and has no client.
- ``reasoning_effort`` (o-series): sent as is. For a reasoning model (``reasoning_effort``
  given, or a model named ``o1``/``o3``/``o4``…/``gpt-5``…) temperature and logprobs are not
  sent (those models reject them; β from logprobs then falls back to 0.7 with a warning),
  and ``max_tokens`` goes as ``max_completion_tokens``.
- ``max_tokens``: a request without one gets :data:`~.base.DEFAULT_MAX_TOKENS` (160), or
  :data:`~.base.DEFAULT_REASONING_MAX_TOKENS` (25,000, sent as ``max_completion_tokens``)
  for a reasoning model. ``finish_reason`` is kept in the response (``length``: cut at the limit).
- Errors: a wrong key, a missing permission or an unknown model → :class:`BackendError`
  with what to do; rate limits, 5xx, timeouts and lost connections →
  :class:`TransientBackendError` (retried with backoff by
  :class:`~causalplan.llm.wrappers.RetryingBackend`, which honours the server's
  ``Retry-After``; the SDK's own retries are off). A malformed HTTP 200 — a body that is not
  JSON (an HTML page), no ``choices``, a choice without ``message``, ``content`` null or
  empty — is a transient fault too: retried, never returned as an answer (so never cached or
  scored). An empty answer cut at the token limit is a :class:`BackendError` (raise
  ``max_tokens``). Every message names the endpoint with its credentials removed
  (:mod:`causalplan.redact`); the API key is never printed, even if the server echoes it.
- Each attempt's timeout is ``timeout_s``, capped by what is left of the step's budget
  (:func:`~.base.remaining_s`, set by ``RetryingBackend(step_timeout_s=...)``), and it bounds
  the **whole** exchange: httpx's timeout is per socket read, so a server trickling its headers
  or body a byte at a time would never time out. The exchange runs in a daemon thread that the
  attempt stops waiting for at its deadline (a transient fault; the thread ends with the
  connection).
- What a 200 answer carries is checked, not trusted: token log-probabilities must be numbers
  ≤ 0 (−inf is probability 0; else the answer is malformed and retried: β and the belief must stay in
  [0, 1]); a ``usage`` that is missing or holds counts that are not whole numbers 0 … 10^9 is replaced by
  tokens counted here (:mod:`causalplan.llm.tokens`) and the answer marked ``usage_estimated``; a
  registered secret the server echoes in the text (an API key) is masked before the answer is
  cached, stored or shown; an answer longer than :data:`~causalplan.limits.MAX_ANSWER_CHARS`
  (a server ignoring ``max_tokens``) is cut there and counts as cut at the limit (``length``).
- Every HTTP answer (200 or an error) is read as it arrives and given up past
  :data:`~causalplan.limits.MAX_RESPONSE_BYTES` (16 MiB) *decoded* — a gzip bomb stops there, with
  bounded memory — as a malformed response (retried; :func:`bounded_http_client`).
- Constrained answers: ``response_format={"type": "json_schema", ...}`` first; a server
  that rejects it (llama-cpp-python's server answers HTTP 500 "Input should be 'text' or
  'json_object'") is retried with llama.cpp's ``{"type": "json_object", "schema": ...}``,
  then plain ``json_object``, then no response format; the first mode that works is kept
  for later calls.
"""

from __future__ import annotations

import email.utils
import functools
import json
import math
import os
import re
import time
from collections.abc import Mapping
from typing import Any

from causalplan.errors import BackendError, TransientBackendError
from causalplan.limits import MAX_ANSWER_CHARS, MAX_RESPONSE_BYTES
from causalplan.redact import install_log_filter, normalise_endpoint, redact, redact_known, redact_url, register_secret
from causalplan.untrusted import valid_text

from .base import (
    DEFAULT_MAX_TOKENS,
    DEFAULT_REASONING_MAX_TOKENS,
    DEFAULT_REQUEST_TIMEOUT_S,
    Backend,
    Capabilities,
    LLMRequest,
    LLMResponse,
    Message,
    is_planning_only,
    remaining_s,
)

#: Response-format modes, most specific first.
MODES = ("json_schema", "json_object_schema", "json_object", "none")

OPENAI_BASE_URL = "https://api.openai.com/v1"

_FORMAT_WORDS = ("response_format", "json_schema", "json_object", "schema")

_REASONING_MODEL = re.compile(r"^(o\d|gpt-5)", re.IGNORECASE)

#: Shortest per-attempt timeout worth starting when the step budget is nearly spent.
_MIN_ATTEMPT_S = 0.05
#: How much longer than an attempt's timeout its exchange is waited for (httpx reports a silent server itself).
_GRACE_S = 0.5
#: Largest token log-probability accepted (0, with room for float rounding in servers).
_MAX_LOGPROB = 1e-6
#: Largest token count taken from a server's ``usage`` (more is nonsense: the tokens are counted here instead).
_MAX_TOKENS_COUNT = 10**9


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


def retry_after_s(headers: Mapping[str, str] | None, now: float | None = None) -> float | None:
    """The wait a server asks for: ``retry-after-ms``, or ``Retry-After`` in seconds or as an
    HTTP date (RFC 9110); None if absent or unreadable. Not capped here (the retrier caps it)."""
    if not headers:
        return None
    get = headers.get
    ms = get("retry-after-ms") or get("Retry-After-Ms")
    if ms:
        try:
            value = float(ms) / 1000.0
            return value if math.isfinite(value) and value >= 0 else None
        except ValueError:
            pass
    text = get("retry-after") or get("Retry-After")
    if not text:
        return None
    text = text.strip()
    try:
        value = float(text)
        return value if math.isfinite(value) and value >= 0 else None
    except ValueError:
        pass
    try:
        when = email.utils.parsedate_to_datetime(text)
    except (TypeError, ValueError, IndexError):
        return None
    if when is None:
        return None
    return max(0.0, when.timestamp() - (time.time() if now is None else now))


def _short(text: object, n: int = 120) -> str:
    text = " ".join(valid_text(str(text)).split())
    return redact(text if len(text) <= n else text[: n - 1] + "…")


class _NoClient:
    """The client of a backend built only to plan (:func:`~.base.planning_only`): any use is an error, so a plan
    cannot send a request even by mistake."""

    def __init__(self, where: str):
        self._where = where

    def __getattr__(self, name: str) -> Any:
        raise BackendError(f"openai backend {self._where}: built only to plan (experiment plan), it sends nothing")


class OpenAICompatBackend(Backend):
    """Chat completions over HTTP with the ``openai`` SDK."""

    name = "openai"

    def __init__(
        self,
        model: str,
        *,
        base_url: str | None = None,
        api_key: str | None = None,
        timeout_s: float = DEFAULT_REQUEST_TIMEOUT_S,
        reasoning_effort: str | None = None,
        top_logprobs: int = 1,
        client: Any = None,
    ):
        if not model:
            raise BackendError("openai backend: name a model, e.g. 'openai:gpt-4o'")
        install_log_filter()
        self.model = model
        self.base_url = base_url or os.environ.get("OPENAI_BASE_URL") or None
        self.reasoning_effort = reasoning_effort
        self.top_logprobs = top_logprobs
        self.timeout_s = float(timeout_s)
        self._mode_index = 0
        if client is None and is_planning_only():  # a plan sends nothing: no key, no SDK, no client
            client = _NoClient(self.where)
        if client is None:
            openai = _openai()
            key = api_key or os.environ.get("OPENAI_API_KEY")
            if not key:
                if self.base_url is None:
                    raise BackendError("openai backend: no API key; set OPENAI_API_KEY (or pass base_url for a local server)")
                key = "not-needed"
            register_secret(key)
            try:
                client = openai.OpenAI(api_key=key, base_url=self.base_url, timeout=self.timeout_s, max_retries=0,
                                       http_client=bounded_http_client(openai))
            except Exception as exc:  # e.g. $OPENAI_BASE_URL with a bad port or host (httpx's InvalidURL)
                raise BackendError(f"openai backend: base URL {self.where} is not a valid URL ({redact(exc)})") from None
        self.client = client

    @property
    def where(self) -> str:
        """The endpoint for messages: the base URL without credentials or query secrets."""
        return redact_url(self.base_url) or "api.openai.com"

    @property
    def endpoint(self) -> str:
        """``scheme://host:port/path`` of the server (what the response cache keys on)."""
        return normalise_endpoint(self.base_url or OPENAI_BASE_URL)

    @property
    def reasoning(self) -> bool:
        return bool(self.reasoning_effort) or is_reasoning_model(self.model)

    @property
    def capabilities(self) -> Capabilities:
        """Free answers by default; the answer limit of a reasoning model covers its hidden reasoning."""
        return Capabilities(max_tokens=DEFAULT_REASONING_MAX_TOKENS if self.reasoning else DEFAULT_MAX_TOKENS)

    @property
    def identity(self) -> dict[str, Any]:
        """Beside name and model, what changes answers: the server, and backend-level options."""
        return {"endpoint": self.endpoint, "reasoning_effort": self.reasoning_effort, "top_logprobs": self.top_logprobs}

    def _kwargs(self, request: LLMRequest, mode: str) -> dict[str, Any]:
        s = request.settings
        kwargs: dict[str, Any] = {"model": self.model, "messages": [m.model_dump() for m in request.messages]}
        effort = self.reasoning_effort
        if effort or is_reasoning_model(self.model):
            if effort:
                kwargs["reasoning_effort"] = effort
            kwargs["max_completion_tokens"] = s.max_tokens or DEFAULT_REASONING_MAX_TOKENS
        else:
            if s.temperature is not None:
                kwargs["temperature"] = s.temperature
            kwargs["max_tokens"] = s.max_tokens or DEFAULT_MAX_TOKENS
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

    def _timeout(self) -> float:
        left = remaining_s()
        if left is None:
            return self.timeout_s
        if left <= _MIN_ATTEMPT_S:
            raise TransientBackendError(f"{self.where}: no time left in this step's budget")
        return min(self.timeout_s, left)

    def generate(self, request: LLMRequest) -> LLMResponse:
        body, mode, latency, kwargs = self._create(request)
        return _response(body, mode, latency, request.settings.logprobs, self.model, self.where, kwargs)

    def generate_many(self, requests: list[LLMRequest]) -> list[LLMResponse]:
        """The k samples of one step (planner option ``samples``) in one request with ``n = k``, when
        they differ only in sample index and seed (the first request's seed is sent). The prompt's
        tokens are counted once (on the first sample) and the completion tokens split evenly over
        the choices. A server that returns fewer choices (some ignore ``n``) is asked for the rest
        one at a time."""
        from causalplan.llm.sampling import same_prompt

        if len(requests) < 2 or not same_prompt(requests):
            return [self.generate(r) for r in requests]
        first = requests[0]
        body, mode, latency, kwargs = self._create(first, n=len(requests))
        choices = body.get("choices")
        choices = [c for c in choices if isinstance(c, dict)][: len(requests)] if isinstance(choices, list) else []
        usage: dict[str, Any] = body["usage"] if isinstance(body.get("usage"), dict) else {}
        completion = _count(usage.get("completion_tokens"))
        details = usage.get("completion_tokens_details")
        reasoning = _count(details.get("reasoning_tokens")) if isinstance(details, dict) else None
        out = []
        for i, choice in enumerate(choices):
            part = dict(usage)
            if completion is not None:  # else each choice's own text is counted (usage_estimated)
                part["completion_tokens"] = completion // max(1, len(choices))
            if reasoning is not None:
                part["completion_tokens_details"] = {"reasoning_tokens": reasoning // max(1, len(choices))}
            if i:
                part["prompt_tokens"] = 0
                part.pop("prompt_tokens_details", None)
            one = {**body, "choices": [choice], "usage": part}
            out.append(_response(one, mode, latency / len(choices), first.settings.logprobs, self.model, self.where, kwargs))
        out += [self.generate(r) for r in requests[len(out) :]]
        return out

    def _create(self, request: LLMRequest, n: int = 1) -> tuple[dict[str, Any], str, float, dict[str, Any]]:
        """One chat-completion exchange: the decoded body, the response format used, the latency, what was sent."""
        openai = _openai()
        where = self.where
        while True:
            mode = MODES[self._mode_index] if request.settings.response_schema is not None else "none"
            kwargs = self._kwargs(request, mode)
            if n > 1:
                kwargs["n"] = n
            t0 = time.perf_counter()
            timeout = self._timeout()
            try:
                raw, text = _within(timeout, where, functools.partial(_exchange, self.client, kwargs, timeout))
            except openai.AuthenticationError as exc:
                raise BackendError(f"{where}: the API key was refused ({_short(exc)}); check OPENAI_API_KEY") from None
            except openai.PermissionDeniedError as exc:
                raise BackendError(f"{where}: no access to model {self.model!r} ({_short(exc)})") from None
            except openai.NotFoundError as exc:
                raise BackendError(
                    f"{where}: unknown model {self.model!r} or wrong base URL ({_short(exc)}); "
                    "check the model name (e.g. openai:gpt-4o) and base_url"
                ) from None
            except openai.RateLimitError as exc:
                wait = retry_after_s(_headers(exc))
                raise TransientBackendError(f"{where}: rate limited ({_short(exc)})", retry_after_s=wait,
                                            rate_limited=True) from None
            except (openai.APITimeoutError, openai.APIConnectionError) as exc:
                if isinstance(exc.__cause__, _too_large_error()):  # a bomb or a server that does not stop
                    raise _malformed(where, str(exc.__cause__)) from None
                raise TransientBackendError(f"{where}: {type(exc).__name__}: {_short(exc)}") from None
            except openai.APIStatusError as exc:
                if mode != "none" and _is_format_rejection(exc):
                    self._mode_index += 1  # fall back to the next response format and ask again
                    continue
                if exc.status_code >= 500 or exc.status_code in (408, 409):
                    wait = retry_after_s(_headers(exc))
                    raise TransientBackendError(
                        f"{where}: server error {exc.status_code} ({_short(exc)})", retry_after_s=wait
                    ) from None
                raise BackendError(f"{where}: request rejected ({exc.status_code}): {_short(exc)}") from None
            except openai.APIError as exc:  # anything else the SDK raises about the exchange
                raise TransientBackendError(f"{where}: {type(exc).__name__}: {_short(exc)}") from None
            latency = time.perf_counter() - t0
            return _decode(raw, text, where), mode, latency, kwargs


@functools.cache
def _too_large_error() -> type[Exception]:
    """The error of an answer past :data:`~causalplan.limits.MAX_RESPONSE_BYTES`: a ``DecodingError`` of the
    SDK's HTTP library (``httpx2`` for openai 3.x), so the SDK reports it as a failed exchange."""
    try:
        import httpx2 as http
    except ImportError:  # pragma: no cover - an SDK on httpx
        import httpx as http  # type: ignore[no-redef]

    class ResponseTooLarge(http.DecodingError):
        """An answer larger than the limit, decoded."""

    return ResponseTooLarge


def bounded_http_client(openai: Any, limit: int = MAX_RESPONSE_BYTES) -> Any:
    """The SDK's default HTTP client, but every answer (200 or not) is read as it arrives and given up past
    ``limit`` bytes *decoded*: a gzip body of 700 KB that unpacks to 700 MiB stops at ``limit``, with the
    memory of ``limit`` and one decoded piece (the HTTP library inflates in pieces of 1 MiB)."""
    too_large = _too_large_error()

    class BoundedClient(openai.DefaultHttpxClient):
        def send(self, request: Any, *, stream: bool = False, **kwargs: Any) -> Any:
            response = super().send(request, stream=True, **kwargs)
            if stream:  # pragma: no cover - causalplan asks for whole answers only
                return response
            chunks, size = [], 0
            try:
                for chunk in response.iter_bytes():
                    size += len(chunk)
                    if size > limit:
                        raise too_large(f"a body larger than {limit:,} bytes decoded (MAX_RESPONSE_BYTES)",
                                        request=request)  # type: ignore[call-arg]
                    chunks.append(chunk)
            finally:
                response.close()
            # what Response.read() would have stored: later reads (.text, .json()) return it
            response._content = b"".join(chunks)
            return response

    return BoundedClient()


def _exchange(client: Any, kwargs: dict[str, Any], timeout: float) -> tuple[Any, str | BaseException]:
    """Send the request and read the whole body (the body's own read error is returned, for :func:`_decode`)."""
    raw = client.chat.completions.with_raw_response.create(**kwargs, timeout=timeout)
    try:
        return raw, str(raw.text)
    except Exception as exc:  # a body that cannot be read or decoded
        return raw, exc


def _within(seconds: float, where: str, fn: Any) -> Any:
    """``fn()`` in a daemon thread, waited for at most ``seconds`` (its exception re-raised here); past
    that, a :class:`TransientBackendError` (the thread is left to end with its connection)."""
    import threading

    box: dict[str, Any] = {}

    def run() -> None:
        try:
            box["value"] = fn()
        except BaseException as exc:  # handed to the caller
            box["error"] = exc

    thread = threading.Thread(target=run, name="causalplan-http", daemon=True)
    thread.start()
    thread.join(seconds + _GRACE_S)  # httpx's own timeout fires first for a server that is silent
    if thread.is_alive():
        raise TransientBackendError(f"{where}: no complete answer within {seconds:.1f} s (timeout_s / step_timeout_s)")
    if "error" in box:
        raise box["error"]
    return box["value"]


def _headers(exc: Any) -> Mapping[str, str] | None:
    response = getattr(exc, "response", None)
    return getattr(response, "headers", None)


def _is_format_rejection(exc: Any) -> bool:
    if exc.status_code not in (400, 422, 500):
        return False
    text = f"{exc} {getattr(exc, 'body', '')}".lower()
    return any(w in text for w in _FORMAT_WORDS)


def _malformed(where: str, what: str) -> TransientBackendError:
    return TransientBackendError(f"{where}: malformed response: {what}")


def _decode(raw: Any, text: str | BaseException, where: str) -> dict[str, Any]:
    """The JSON body of an HTTP 200 (``text``, or the error reading it), or a transient 'malformed
    response' error saying what it was."""
    headers = getattr(raw, "headers", None) or {}
    content_type = str(headers.get("content-type", "")).split(";")[0].strip().lower()
    if isinstance(text, BaseException):
        raise _malformed(where, f"unreadable body ({type(text).__name__})")
    if not str(text).strip():
        raise _malformed(where, "an empty body")
    if content_type and "json" not in content_type:
        raise _malformed(where, f"a {content_type} body instead of JSON: {_short(text, 80)!r}")
    try:
        body = json.loads(text)
        if not isinstance(body, dict):
            raise _malformed(where, f"a JSON {type(body).__name__} instead of an object")
        if "error" in body and not body.get("choices"):
            raise _malformed(where, f"an error in an HTTP 200 body: {_short(json.dumps(body['error']), 160)}")
    except ValueError:
        raise _malformed(where, f"a body that is not JSON: {_short(text, 80)!r}") from None
    except RecursionError:  # the decoder recurses per level: 100,000 brackets are a malformed body, not a crash
        raise _malformed(where, "JSON nested too deeply (lists or objects inside each other)") from None
    return body


def _get(value: Any, key: str) -> Any:
    return value.get(key) if isinstance(value, dict) else None


def _response(
    body: dict[str, Any], mode: str, latency: float, want_logprobs: bool, model: str, where: str, sent: dict[str, Any]
) -> LLMResponse:
    choices = body.get("choices")
    if not isinstance(choices, list) or not choices:
        raise _malformed(where, "no choices" if not choices else f"'choices' is a {type(choices).__name__}")
    choice = choices[0]
    message = _get(choice, "message")
    if not isinstance(message, dict):
        raise _malformed(where, "a choice without a message")
    content = message.get("content")
    finish = _get(choice, "finish_reason")
    finish = str(finish) if finish is not None else None
    if content is not None and not isinstance(content, str):
        raise _malformed(where, f"the message content is a {type(content).__name__}, not text")
    content = valid_text(content) if content else content  # a lone surrogate ("\\ud800") cannot be encoded
    if not content or not content.strip():
        what = "null" if content is None else "empty"
        if finish == "length":
            limit = sent.get("max_completion_tokens", sent.get("max_tokens"))
            name = "max_completion_tokens" if "max_completion_tokens" in sent else "max_tokens"
            raise BackendError(
                f"{where}: the answer was cut at {name}={limit} before any text (a reasoning model spends the limit "
                "on hidden reasoning); raise max_tokens"
            )
        raise _malformed(where, f"{what} message content (finish_reason {finish})")
    if len(content) > MAX_ANSWER_CHARS:  # a server that ignores max_tokens: cut, as an answer at the limit is
        content, finish = content[:MAX_ANSWER_CHARS], "length"
    usage: dict[str, Any] = body["usage"] if isinstance(body.get("usage"), dict) else {}
    details: dict[str, Any] = usage["prompt_tokens_details"] if isinstance(usage.get("prompt_tokens_details"), dict) else {}
    cached = details.get("cached_tokens")
    prompt_tokens, completion_tokens = _count(usage.get("prompt_tokens")), _count(usage.get("completion_tokens"))
    estimated = prompt_tokens is None or completion_tokens is None
    if prompt_tokens is None or completion_tokens is None:  # no usage, or not token counts: counted here, marked so
        from causalplan.llm.tokens import counter_for

        counter = counter_for(model)
        if prompt_tokens is None:
            prompt_tokens = counter.count([Message(**m) for m in sent.get("messages", ()) if isinstance(m, dict)])
        if completion_tokens is None:
            completion_tokens = counter.count_text(content)
    out_details = usage.get("completion_tokens_details")
    reasoning = _count(out_details.get("reasoning_tokens")) if isinstance(out_details, dict) else None
    fingerprint = body.get("system_fingerprint")
    logprobs = None
    if want_logprobs:
        lp = _get(choice, "logprobs")
        tokens = _get(lp, "content") or []
        if isinstance(tokens, list):
            logprobs = tuple(
                float(t["logprob"]) for t in tokens
                if isinstance(t, dict) and isinstance(t.get("logprob"), int | float) and not isinstance(t["logprob"], bool)
            )
            bad = next((x for x in logprobs if math.isnan(x) or x > _MAX_LOGPROB), None)  # −inf: probability 0
            if bad is not None:
                raise _malformed(where, f"a token log-probability of {bad!r} (a log-probability is a number ≤ 0)")
    return LLMResponse(
        text=redact_known(content),  # an API key the server echoed is masked (the same text otherwise)
        model=valid_text(str(body.get("model") or model)),
        prompt_tokens=prompt_tokens,
        completion_tokens=completion_tokens,
        cached_prompt_tokens=_int(cached) if cached is not None else None,
        reasoning_tokens=reasoning,
        usage_estimated=estimated,
        system_fingerprint=valid_text(fingerprint[:200]) if isinstance(fingerprint, str) and fingerprint else None,
        latency_s=latency,
        token_logprobs=logprobs or None,
        finish_reason=finish,
        response_format=mode,
    )


def _count(value: Any) -> int | None:
    """A token count the server reports: a whole number 0 … 10^9, else None (missing or nonsense: the answer's
    tokens are then counted here and marked as estimated)."""
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        return None
    return int(value) if 0 <= value <= _MAX_TOKENS_COUNT and value == int(value) else None


def _int(value: Any) -> int:
    """:func:`_count`, 0 where it is None."""
    found = _count(value)
    return 0 if found is None else found
