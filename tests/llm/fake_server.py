"""A fake OpenAI-compatible chat-completions server for fault injection (stdlib only).

It listens on 127.0.0.1 on a random port, serves ``POST …/chat/completions`` and
``GET …/models`` in a background thread, and stops itself after ``lifetime_s`` seconds or
``max_requests`` requests (whichever comes first), so a failing test never leaves it running.

``modes`` is one mode or a list of modes taken in order, one per chat request, the last one
repeating: ``FakeServer(["server-error", "ok"])`` fails once and then answers. The modes:

=================  ==========================================================================
ok                 a normal answer (``answer``), ``finish_reason`` stop, usage counts
ok-logprobs        the same with per-token logprobs (``logprobs.content[].logprob``)
empty-choices      HTTP 200 with ``"choices": []``
non-json           HTTP 200, ``Content-Type: application/json``, a body that is not JSON
html-page          HTTP 200, ``Content-Type: text/html``, a captive-portal style page
no-message         HTTP 200, a choice without ``message``
null-content       HTTP 200, ``"content": null``
empty-content      HTTP 200, ``"content": ""``
truncated          HTTP 200, the answer cut in the middle, ``finish_reason`` length
rate-limited       HTTP 429 with ``Retry-After: <retry_after>`` (seconds, or an HTTP date)
server-error       HTTP 500
500-then-ok        shorthand for ``["server-error", "ok"]``
hang               sleeps ``hang_s`` before answering (longer than the client's timeout)
unauthorized       HTTP 401 whose body echoes the ``Authorization`` header (a leaky server)
schema-500         like ``llama_cpp.server``: HTTP 500 "Input should be 'text' or 'json_object'"
                   for ``response_format`` type ``json_schema``, a normal answer otherwise
trickle            a normal answer sent one byte every ``trickle_s`` (no single read times out)
trickle-headers    the status line and headers sent that way, then the answer
logprob-positive   an answer whose token log-probabilities include 2.0 (a "probability" of 7.4)
logprob-nan        the same with NaN
usage-nonsense     usage counts of 10^30, −50 and "lots"
no-usage           a normal answer without ``usage``
reasoning          a normal answer whose usage holds reasoning tokens, with a ``system_fingerprint``
reset              the connection closed without an answer (a reset)
echo-key           an answer whose text holds the request's ``Authorization`` header
huge-answer        a 2 MB answer (a server that ignores ``max_tokens``)
gzip-bomb          HTTP 200, ``Content-Encoding: gzip``: 3 MB on the wire that unpack to ``bomb_mib`` MiB (700)
gzip-bomb-500      the same bomb as the body of an HTTP 500 (an error answer is read too)
huge-body          HTTP 200, ``bomb_mib`` MiB sent uncompressed, a MiB at a time (a server that never stops)
logprob-strings    an answer whose token log-probabilities are strings (``"-0.1"``)
deep-json          HTTP 200 whose JSON body nests ``depth`` lists (100,000) inside each other
deep-json-500      the same nesting as the body of an HTTP 500
=================  ==========================================================================

``error_message`` replaces the message of the ``server-error`` and ``rate-limited`` answers (a server that
sends terminal control sequences in its errors, say).

Every request is recorded in :attr:`FakeServer.requests` (path, headers with lower-case names, JSON body), and
every request answered with HTTP 200 is counted by its body (:attr:`FakeServer.answered`: SHA-256 of the body's
canonical JSON → times answered), so a test can tell whether an identical request was answered twice.

A load like an API's (``ok``, ``ok-logprobs`` and ``reasoning`` answers): ``latency_s=(lo, hi)`` waits a uniform
time before answering; ``max_concurrent=N`` refuses a request past N in flight with HTTP 429; ``p_429`` refuses
that fraction of the others at random (seeded by ``seed``); each 429 carries ``Retry-After: <retry_after>`` or,
with ``retry_after_ms``, ``retry-after-ms``. ``answers`` (a list) answers each request with the entry its
messages hash to (the same request, the same answer; another history, maybe another action), instead of
``answer``.
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import json
import random
import socket
import threading
import time
import zlib
from collections import Counter
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Any

#: An answer the llm / llm+hcm planners parse on the wall lamp (troubleshooting).
DEFAULT_ANSWER = json.dumps(
    {"reasoning": "the bulb is the usual suspect", "next_step": {"action": "Replace", "parts": ["Lightbulb"]}}
)

MODES = (
    "ok",
    "ok-logprobs",
    "empty-choices",
    "non-json",
    "html-page",
    "no-message",
    "null-content",
    "empty-content",
    "truncated",
    "rate-limited",
    "server-error",
    "500-then-ok",
    "hang",
    "unauthorized",
    "schema-500",
    "trickle",
    "trickle-headers",
    "logprob-positive",
    "logprob-nan",
    "usage-nonsense",
    "no-usage",
    "reasoning",
    "reset",
    "echo-key",
    "huge-answer",
    "gzip-bomb",
    "gzip-bomb-500",
    "huge-body",
    "logprob-strings",
    "deep-json",
    "deep-json-500",
)

_ALIASES = {"500-then-ok": ["server-error", "ok"]}

LLAMA_CPP_SCHEMA_ERROR = (
    "[{'type': 'literal_error', 'loc': ('body', 'response_format', 'type'), "
    "'msg': \"Input should be 'text' or 'json_object'\", 'input': 'json_schema', "
    "'ctx': {'expected': \"'text' or 'json_object'\"}}]"
)


#: A client (``python -c MEMORY_CLIENT URL``) that asks the server at URL once (two attempts) and prints its
#: outcome and its own peak RSS as JSON; the HTTP-limit test and benchmarks/robustness.py run it.
MEMORY_CLIENT = """
import json, sys
from causalplan.llm.backends.base import LLMRequest, Message
from causalplan.llm.backends.openai_compat import OpenAICompatBackend
from causalplan.llm.wrappers import RetryingBackend

backend = RetryingBackend(OpenAICompatBackend("fake", base_url=sys.argv[1], timeout_s=100), attempts=2,
                          base_delay_s=0.0, step_timeout_s=None)
try:
    backend.generate(LLMRequest(messages=(Message(role="user", content="hi"),)))
    outcome = "answered"
except Exception as exc:
    outcome = f"{type(exc).__name__}: {exc}"
# VmHWM: this process's own peak (ru_maxrss is inherited across fork and exec on Linux, so a child of a big
# pytest process would report the parent's peak)
hwm = next(line for line in open("/proc/self/status") if line.startswith("VmHWM:"))
print(json.dumps({"outcome": outcome, "max_rss_mb": int(hwm.split()[1]) / 1024}))
"""


@functools.cache
def gzip_bomb(mib: int) -> bytes:
    """One gzip member that unpacks to ``mib`` MiB (a JSON object's start, then spaces), compressed 4 MiB at a
    time (the bomb is never whole in memory) and kept for the next request: ~1.7 s once, 3.2 MB for 700 MiB."""
    packer = zlib.compressobj(1, zlib.DEFLATED, 16 + zlib.MAX_WBITS)
    block = b" " * (4 << 20)
    parts = [packer.compress(b'{"choices": [{"message": {"content": "')]
    parts += [packer.compress(block) for _ in range(max(1, mib // 4))]
    parts.append(packer.flush())
    return b"".join(parts)


def _expand(modes: str | Sequence[str]) -> list[str]:
    items = [modes] if isinstance(modes, str) else list(modes)
    out: list[str] = []
    for m in items:
        if m not in MODES:
            raise ValueError(f"unknown fake-server mode {m!r}; one of {', '.join(MODES)}")
        out.extend(_ALIASES.get(m, [m]))
    return out


class FakeServer:
    """See the module docstring. Use as a context manager, or call :meth:`start` / :meth:`stop`."""

    def __init__(
        self,
        modes: str | Sequence[str] = "ok",
        *,
        answer: str = DEFAULT_ANSWER,
        retry_after: str = "1",
        hang_s: float = 3.0,
        trickle_s: float = 0.05,
        bomb_mib: int = 700,
        lifetime_s: float = 120.0,
        max_requests: int = 500,
        latency_s: tuple[float, float] | None = None,
        max_concurrent: int | None = None,
        p_429: float = 0.0,
        retry_after_ms: str | None = None,
        answers: Sequence[str] | None = None,
        seed: int = 0,
        realistic_usage: bool = False,
        depth: int = 100_000,
        error_message: str | None = None,
    ):
        self.script = _expand(modes)
        self.depth = depth
        self.error_message = error_message
        self.latency_s = latency_s
        self.max_concurrent = max_concurrent
        self.p_429 = p_429
        self.retry_after_ms = retry_after_ms
        self.answers = list(answers) if answers else None
        self.realistic_usage = realistic_usage
        self._rng = random.Random(seed)
        self.answered: Counter[str] = Counter()
        self.in_flight = 0
        self.peak_concurrent = 0
        self.refused_429 = 0
        self.answer = answer
        self.retry_after = retry_after
        self.hang_s = hang_s
        self.trickle_s = trickle_s
        self.bomb_mib = bomb_mib
        self.lifetime_s = lifetime_s
        self.max_requests = max_requests
        self.requests: list[dict[str, Any]] = []
        self._lock = threading.Lock()
        self._chat_calls = 0
        self._httpd: ThreadingHTTPServer | None = None
        self._stopped = threading.Event()

    # ----- lifecycle -------------------------------------------------------------------
    @property
    def port(self) -> int:
        assert self._httpd is not None, "start the server first"
        return int(self._httpd.server_address[1])

    @property
    def url(self) -> str:
        """The base URL to give the client (``http://127.0.0.1:PORT/v1``)."""
        return f"http://127.0.0.1:{self.port}/v1"

    def start(self) -> FakeServer:
        server = self

        class Handler(_Handler):
            fake = server

        httpd = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        httpd.daemon_threads = True
        httpd.block_on_close = False
        self._httpd = httpd
        threading.Thread(target=httpd.serve_forever, kwargs={"poll_interval": 0.05}, daemon=True).start()
        timer = threading.Timer(self.lifetime_s, self.stop)
        timer.daemon = True
        timer.start()
        return self

    def stop(self) -> None:
        if self._httpd is None or self._stopped.is_set():
            return
        self._stopped.set()
        threading.Thread(target=self._shutdown, daemon=True).start()

    def _shutdown(self) -> None:
        assert self._httpd is not None
        self._httpd.shutdown()
        self._httpd.server_close()

    def __enter__(self) -> FakeServer:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    @property
    def chat_calls(self) -> int:
        return self._chat_calls

    # ----- answers ---------------------------------------------------------------------
    def next_mode(self) -> str:
        with self._lock:
            i = self._chat_calls
            self._chat_calls += 1
            if self._chat_calls >= self.max_requests:
                self.stop()
        return self.script[min(i, len(self.script) - 1)]

    def prompt_tokens(self, body: dict[str, Any]) -> int:
        """The prompt tokens the server reports: 42, or with ``realistic_usage`` about 4 characters a token of the
        messages (what an API would bill, near enough for a budget to be tested against)."""
        if not self.realistic_usage:
            return 42
        messages = body.get("messages") if isinstance(body.get("messages"), list) else []
        return max(1, sum(len(str(m.get("content", ""))) for m in messages if isinstance(m, dict)) // 4)

    def answer_for(self, body: dict[str, Any]) -> str:
        """The answer to this request: ``answer``, or the entry of ``answers`` its messages hash to."""
        if not self.answers:
            return self.answer
        digest = hashlib.sha256(json.dumps(body.get("messages"), sort_keys=True).encode()).digest()
        return self.answers[int.from_bytes(digest[:4], "little") % len(self.answers)]

    def admit(self) -> bool:
        """A request of the API-like load starts: False when it is refused with a 429 (past ``max_concurrent`` in
        flight, or one of the ``p_429`` at random); else it counts as in flight until :meth:`done`."""
        with self._lock:
            over = self.max_concurrent is not None and self.in_flight >= self.max_concurrent
            if over or (self.p_429 and self._rng.random() < self.p_429):
                self.refused_429 += 1
                return False
            self.in_flight += 1
            self.peak_concurrent = max(self.peak_concurrent, self.in_flight)
            wait = self._rng.uniform(*self.latency_s) if self.latency_s else 0.0
        if wait:
            time.sleep(wait)
        return True

    def done(self, body: dict[str, Any], status: int) -> None:
        with self._lock:
            self.in_flight -= 1
            if status == 200:
                self.answered[hashlib.sha256(json.dumps(body, sort_keys=True).encode()).hexdigest()] += 1

    @property
    def duplicates(self) -> int:
        """Answers given to a request already answered once (byte-identical bodies)."""
        return sum(n - 1 for n in self.answered.values())

    def completion(self, body: dict[str, Any], text: str | None, *, finish: str = "stop", logprobs: bool = False) -> dict:
        choice: dict[str, Any] = {"index": 0, "message": {"role": "assistant", "content": text}, "finish_reason": finish}
        if logprobs:
            tokens = (text or "").split(" ")
            content = [{"token": t, "logprob": -0.1 * (i % 3), "top_logprobs": []} for i, t in enumerate(tokens)]
            choice["logprobs"] = {"content": content}
        n = body.get("n") if isinstance(body.get("n"), int) and body.get("n", 1) > 1 else 1  # n choices, for k samples a step
        return {
            "id": "chatcmpl-fake",
            "object": "chat.completion",
            "created": int(time.time()),
            "model": str(body.get("model", "fake")),
            "choices": [{**choice, "index": i} for i in range(n)],
            "usage": {"prompt_tokens": self.prompt_tokens(body), "completion_tokens": n * max(1, len((text or "").split())),
                      "total_tokens": 50},
        }


class _Handler(BaseHTTPRequestHandler):
    fake: FakeServer
    protocol_version = "HTTP/1.1"

    def log_message(self, format: str, *args: Any) -> None:  # quiet
        pass

    def handle(self) -> None:
        try:
            super().handle()
        except (ConnectionResetError, BrokenPipeError):  # the client hung up (a bomb it gave up reading)
            pass

    def _send(self, status: int, payload: Any, *, content_type: str = "application/json", headers: dict[str, str] | None = None):
        data = payload if isinstance(payload, bytes) else (payload if isinstance(payload, str) else json.dumps(payload)).encode()
        try:
            self.send_response(status)
            self.send_header("Content-Type", content_type)
            self.send_header("Content-Length", str(len(data)))
            for k, v in (headers or {}).items():
                self.send_header(k, v)
            self.end_headers()
            self.wfile.write(data)
        except (BrokenPipeError, ConnectionResetError):  # the client gave up (timeout)
            pass

    def _trickle(self, payload: dict[str, Any], *, headers_too: bool) -> None:
        """A 200 whose bytes come one every ``trickle_s``: the headers too, or only the body."""
        data = json.dumps(payload).encode()
        head = (f"HTTP/1.1 200 OK\r\nContent-Type: application/json\r\nContent-Length: {len(data)}\r\n\r\n").encode()
        try:
            if headers_too:
                for i in range(len(head)):
                    self.wfile.write(head[i : i + 1])
                    self.wfile.flush()
                    time.sleep(self.fake.trickle_s)
            else:
                self.wfile.write(head)
            for i in range(len(data)):
                self.wfile.write(data[i : i + 1])
                self.wfile.flush()
                time.sleep(self.fake.trickle_s)
        except (BrokenPipeError, ConnectionResetError):  # the client gave up
            pass

    def _huge_body(self, mib: int) -> None:
        """A 200 of ``mib`` MiB of spaces after a JSON object's start, written a MiB at a time until the client hangs up."""
        head = b'{"choices": [{"message": {"content": "'
        try:
            self.send_response(200)
            self.send_header("Content-Type", "application/json")
            self.send_header("Content-Length", str(len(head) + (mib << 20)))
            self.end_headers()
            self.wfile.write(head)
            block = b" " * (1 << 20)
            for _ in range(mib):
                self.wfile.write(block)
        except (BrokenPipeError, ConnectionResetError):  # the client gave up, as it should
            pass

    def do_GET(self) -> None:
        if self.path.rstrip("/").endswith("/models"):
            self._send(200, {"object": "list", "data": [{"id": "fake", "object": "model"}]})
        else:
            self._send(404, {"error": {"message": f"no route {self.path}"}})

    def do_POST(self) -> None:
        fake = self.fake
        length = int(self.headers.get("Content-Length") or 0)
        raw = self.rfile.read(length) if length else b""
        try:
            body = json.loads(raw or b"{}")
        except ValueError:
            body = {}
        fake.requests.append({"path": self.path, "headers": {k.lower(): v for k, v in self.headers.items()}, "body": body})
        if not self.path.rstrip("/").endswith("/chat/completions"):
            self._send(404, {"error": {"message": f"no route {self.path}"}})
            return
        mode = fake.next_mode()
        answer = fake.answer_for(body)
        if mode in ("ok", "ok-logprobs", "reasoning"):
            if not fake.admit():
                err = {"error": {"message": "Rate limit reached", "type": "requests", "code": "rate_limit_exceeded"}}
                wait = {"retry-after-ms": fake.retry_after_ms} if fake.retry_after_ms else {"Retry-After": fake.retry_after}
                self._send(429, err, headers=wait)
                return
            out = fake.completion(body, answer, logprobs=mode == "ok-logprobs")
            if mode == "reasoning":
                out["usage"]["completion_tokens"] += 700
                out["usage"]["completion_tokens_details"] = {"reasoning_tokens": 700}
                out["usage"]["prompt_tokens_details"] = {"cached_tokens": 32}
                out["system_fingerprint"] = "fp_fake_1"
            try:
                self._send(200, out)
            finally:
                fake.done(body, 200)
        elif mode == "reset":
            self.close_connection = True
            with contextlib.suppress(OSError):
                self.connection.shutdown(socket.SHUT_RDWR)
        elif mode == "empty-choices":
            self._send(200, {**fake.completion(body, answer), "choices": []})
        elif mode == "non-json":
            self._send(200, "this is {not json", content_type="application/json")
        elif mode == "html-page":
            page = "<!DOCTYPE html><html><head><title>Sign in</title></head><body><h1>Wi-Fi login</h1></body></html>"
            self._send(200, page, content_type="text/html; charset=utf-8")
        elif mode == "no-message":
            out = fake.completion(body, answer)
            del out["choices"][0]["message"]
            self._send(200, out)
        elif mode == "null-content":
            self._send(200, fake.completion(body, None))
        elif mode == "empty-content":
            self._send(200, fake.completion(body, ""))
        elif mode == "truncated":
            self._send(200, fake.completion(body, answer[: max(1, len(answer) // 3)], finish="length"))
        elif mode == "rate-limited":
            message = fake.error_message or "Rate limit reached"
            err = {"error": {"message": message, "type": "requests", "code": "rate_limit_exceeded"}}
            self._send(429, err, headers={"Retry-After": fake.retry_after})
        elif mode == "server-error":
            self._send(500, {"error": {"message": fake.error_message or "internal error", "type": "server_error"}})
        elif mode == "hang":
            time.sleep(fake.hang_s)
            self._send(200, fake.completion(body, answer))
        elif mode == "unauthorized":
            key = self.headers.get("Authorization", "")
            message = f"Incorrect API key provided: {key}"
            self._send(401, {"error": {"message": message, "type": "invalid_request_error", "code": "invalid_api_key"}})
        elif mode == "schema-500":
            fmt = body.get("response_format") or {}
            if isinstance(fmt, dict) and fmt.get("type") == "json_schema":
                err = {"error": {"message": LLAMA_CPP_SCHEMA_ERROR, "type": "internal_server_error", "param": None, "code": None}}
                self._send(500, err)
            else:
                self._send(200, fake.completion(body, answer, logprobs=bool(body.get("logprobs"))))
        elif mode in ("trickle", "trickle-headers"):
            self._trickle(fake.completion(body, answer), headers_too=mode == "trickle-headers")
        elif mode in ("logprob-positive", "logprob-nan"):
            out = fake.completion(body, answer, logprobs=True)
            out["choices"][0]["logprobs"]["content"][1]["logprob"] = 2.0 if mode == "logprob-positive" else float("nan")
            self._send(200, json.dumps(out))  # json.dumps writes NaN, as a sloppy server would
        elif mode == "usage-nonsense":
            out = fake.completion(body, answer)
            out["usage"] = {"prompt_tokens": 10**30, "completion_tokens": -50, "total_tokens": "lots"}
            self._send(200, out)
        elif mode == "no-usage":
            out = fake.completion(body, answer)
            del out["usage"]
            self._send(200, out)
        elif mode == "echo-key":
            text = json.dumps({"reasoning": f"you sent {self.headers.get('Authorization', '')}",
                               "next_step": {"action": "Replace", "parts": ["Lightbulb"]}})
            self._send(200, fake.completion(body, text))
        elif mode == "huge-answer":
            self._send(200, fake.completion(body, answer + " " * 2_000_000))
        elif mode in ("gzip-bomb", "gzip-bomb-500"):
            self._send(200 if mode == "gzip-bomb" else 500, gzip_bomb(fake.bomb_mib), headers={"Content-Encoding": "gzip"})
        elif mode == "huge-body":
            self._huge_body(fake.bomb_mib)
        elif mode == "logprob-strings":
            out = fake.completion(body, answer, logprobs=True)
            for token in out["choices"][0]["logprobs"]["content"]:
                token["logprob"] = str(token["logprob"])
            self._send(200, out)
        elif mode in ("deep-json", "deep-json-500"):
            nested = '{"choices": ' + "[" * fake.depth + "]" * fake.depth + "}"
            self._send(200 if mode == "deep-json" else 500, nested)
        else:  # pragma: no cover - _expand rejects unknown modes
            self._send(500, {"error": {"message": f"bad mode {mode}"}})


@contextmanager
def fake_server(modes: str | Sequence[str] = "ok", **kwargs: Any) -> Iterator[FakeServer]:
    """``with fake_server("null-content") as srv: …srv.url…``"""
    srv = FakeServer(modes, **kwargs).start()
    try:
        yield srv
    finally:
        srv.stop()
