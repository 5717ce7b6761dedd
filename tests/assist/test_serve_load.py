"""`causalplan serve` under load and against clients that hold it up: the planner work on a fixed number of
threads with a bounded queue (503 with Retry-After past it), a bounded number of starts going at once per
client address (429), sessions leaving memory once idle or past the number kept (and served again from the
store), a deadline for receiving a request's headers and its body (408, closed), a session id longer than
Python converts (404, not a 500), and clients that leave in the middle of a request (nothing logged).

The figures under load (threads, RSS, seconds) are measured by ``benchmarks/serve_load.py``, never here:
these tests assert what is answered, what is stored and what is kept, not how fast.

The new names are imported inside the tests, so that on code without them each test fails for its own reason.
"""

from __future__ import annotations

import gc
import logging
import re
import socket
import threading
import time
import weakref
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import pytest

pytest.importorskip("starlette")
pytest.importorskip("httpx")
pytest.importorskip("uvicorn")
import httpx
from serve_helpers import GATE, START_GATE, WAIT_S, GatedGreedy, held, settled, started
from starlette.testclient import TestClient

from causalplan.assist import AssistStore, create_session
from causalplan.assist.web import create_app
from causalplan.planners.options import GreedyOptions
from causalplan.planners.registry import register_planner

FORM = {"object": "wall_lamp", "task": "troubleshooting", "planner": "gated-greedy", "seed": "1"}


@pytest.fixture(autouse=True)
def _gated() -> Iterator[None]:
    register_planner("gated-greedy", GatedGreedy, options=GreedyOptions)
    GATE.set()
    START_GATE.set()
    yield
    GATE.set()
    START_GATE.set()


def _client(app: Any, address: str = "10.0.0.1") -> TestClient:
    return TestClient(app, base_url="http://127.0.0.1", client=(address, 40000))


def _token(client: TestClient) -> str:
    m = re.search(r'name="start" value="([^"]+)"', client.get("/").text)
    assert m, "no start token in the form"
    return m.group(1)


def _post(client: TestClient, token: str) -> httpx.Response:
    return client.post("/sessions", data={**FORM, "start": token}, follow_redirects=False)


def _error(page: httpx.Response) -> str:
    m = re.search(r'id="error"[^>]*>([^<]*)<', page.text)
    return m.group(1) if m else ""


def _wait_for(done: Any, what: str) -> None:
    deadline = time.monotonic() + WAIT_S
    while not done():
        assert time.monotonic() < deadline, what
        time.sleep(0.02)


# ----- the planner work: a fixed number of threads, a bounded queue ------------------------------------------
def test_starts_past_the_threads_and_the_queue_are_a_503_with_retry_after(store: Path) -> None:
    """500 starts at once were all taken, each on a thread of its own (631 threads, 589 MB). Now ``jobs``
    run, ``queue`` wait (their page says so) and the next one is refused before anything is stored."""
    from causalplan.assist.pool import WAITING
    from causalplan.assist.serving import ServeLimits

    limits = ServeLimits()
    app = create_app(str(store))
    taken = limits.jobs + limits.queue
    clients = [_client(app, f"10.0.{k // 200}.{k % 200 + 1}") for k in range(taken + 1)]  # one start each
    with held(START_GATE):  # every start waits: the threads and the queue fill up
        answers = [_post(c, _token(c)) for c in clients]
        assert [a.status_code for a in answers[:taken]] == [303] * taken
        refused = answers[-1]
        assert refused.status_code == 503 and refused.headers["retry-after"] == str(limits.retry_after_s)
        assert "the server is busy" in _error(refused) and 'id="new-session"' in refused.text  # the form again
        last = clients[taken - 1].get(answers[taken - 1].headers["location"])
        assert 'id="working"' in last.text and WAITING in last.text  # queued: it says it waits its turn
        workers = [t for t in threading.enumerate() if t.name.startswith(app.state.pool.workers.name)]
        assert len(workers) == limits.jobs
        assert AssistStore(store).sessions() == []
    for client, answer in zip(clients[:taken], answers[:taken], strict=True):
        started(client, answer)
    assert len(AssistStore(store).sessions()) == taken  # the queued ones were started, the refused one not


def test_a_client_has_a_bounded_number_of_starts_going(store: Path) -> None:
    from causalplan.assist.serving import ServeLimits

    limits = ServeLimits()
    app = create_app(str(store))
    one, other = _client(app, "10.0.0.1"), _client(app, "10.0.0.2")
    with held(START_GATE):
        tokens = [_token(one) for _ in range(limits.starts_per_client + 1)]
        going = [_post(one, t) for t in tokens[:-1]]
        assert [a.status_code for a in going] == [303] * limits.starts_per_client
        refused = _post(one, tokens[-1])
        assert refused.status_code == 429 and refused.headers["retry-after"] == str(limits.retry_after_s)
        assert f"{limits.starts_per_client} sessions of yours are being started" in _error(refused)
        again = _post(one, tokens[0])  # a second click of a start that is going: the same start, not refused
        assert again.status_code == 303 and again.headers["location"] == f"/starts/{tokens[0]}"
        others = _post(other, _token(other))
        assert others.status_code == 303  # another client is not held up
    for answer in going:
        started(one, answer)
    started(other, others)
    assert started(one, _post(one, tokens[-1])).status_code == 303  # its starts are done: it may start again
    assert len(AssistStore(store).sessions()) == limits.starts_per_client + 2


def test_an_answer_while_every_thread_is_busy_is_stored_and_its_page_says_to_wait(store: Path) -> None:
    from causalplan.assist.serving import ServeLimits

    app = create_app(str(store), limits=ServeLimits(jobs=1, queue=0, retry_after_s=3))
    client = _client(app)
    page = settled(client, client.post("/sessions", data={**FORM, "start": _token(client)}))
    assert page.url.path == "/sessions/1"
    revision = re.search(r'name="revision" value="(\d+)"', page.text)
    step = re.search(r'name="step" value="(\d+)"', page.text)
    assert revision and step
    with held(GATE):
        busy = started(client, _post(client, _token(client)))  # session 2: its first step takes the one thread
        assert busy.status_code == 303 and AssistStore(store).revision(2) is not None
        working = client.get("/sessions/2")
        assert 'id="working"' in working.text
        answered = client.post("/sessions/1/answer", data={"answer": "n", "revision": revision.group(1), "step": step.group(1)},
                               follow_redirects=False)
        assert answered.status_code == 303 and len(AssistStore(store).steps(1)) == 1  # the answer is stored
        waiting = client.get("/sessions/1")
        assert waiting.status_code == 503 and waiting.headers["retry-after"] == "3"
        assert '<meta http-equiv="refresh" content="3">' in waiting.text and "the server is busy" in _error(waiting)
    page = settled(client, client.get("/sessions/1"))  # the thread is free again: step 2 is planned
    assert page.status_code == 200 and 'data-step="2"' in page.text


def test_the_workers_run_the_work_on_at_most_size_threads(store: Path) -> None:
    from causalplan.assist.pool import Busy, Workers

    workers = Workers(size=2, queue=3, retry_after=7, name="test-workers")
    gate, ran = threading.Event(), []
    for k in range(5):
        workers.submit(lambda k=k: (gate.wait(WAIT_S), ran.append(k)))
    with pytest.raises(Busy) as refused:
        workers.submit(lambda: None)
    assert refused.value.status == 503 and refused.value.retry_after == 7
    assert len([t for t in threading.enumerate() if t.name.startswith("test-workers")]) == 2
    gate.set()
    _wait_for(lambda: len(ran) == 5 and workers.pending == 0, "the work never ran")
    assert sorted(ran) == [0, 1, 2, 3, 4] and workers.size == 2
    workers.submit(lambda: ran.append(5))  # room again
    _wait_for(lambda: len(ran) == 6, "the work never ran")


# ----- sessions leave memory ----------------------------------------------------------------------------------
def test_sessions_leave_memory_when_idle_or_past_the_number_kept_and_come_back_from_the_store(
        store: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Every session served stayed in memory (589 MB for 500, never given back)."""
    from causalplan.assist import pool as pool_module
    from causalplan.assist.pool import SessionPool
    from causalplan.assist.serving import ServeLimits

    given_back: list[int] = []
    monkeypatch.setattr(pool_module, "give_back_memory", lambda: given_back.append(1))

    st = AssistStore(store)
    ids = []
    for seed in range(3):
        session = create_session(st, "wall_lamp", "troubleshooting", "greedy", seed=seed)
        session.suggest()
        session.answer("n")
        ids.append(session.id)
    now = [0.0]
    pool = SessionPool(st, ServeLimits(keep_sessions=2, idle_s=60), clock=lambda: now[0], timer=False)
    before = [pool.run(i, lambda s: (s.history(), str(s.suggest().action))) for i in ids]  # type: ignore[union-attr]
    first = weakref.ref(pool.run(ids[0], lambda s: s))
    pool.run(ids[1], lambda s: None)
    pool.run(ids[2], lambda s: None)
    assert pool.in_memory() == ids[1:]  # the least recently used left: two are kept
    gc.collect()
    assert first() is None  # and it is given back, not kept alive somewhere else
    now[0] = 61.0
    pool.run(ids[2], lambda s: None)  # in use now; the other one has been idle for 61 s
    assert pool.in_memory() == ids[2:]
    assert given_back == []  # the heap is handed back by the sweep, not in a request
    now[0] = 122.0
    pool.sweep()  # the timer's sweep: no request needed
    assert pool.in_memory() == [] and given_back == [1]  # once for every session that left since the last time
    pool.sweep()
    assert given_back == [1]  # nothing left since: nothing to give back
    after = [pool.run(i, lambda s: (s.history(), str(s.suggest().action))) for i in ids]  # type: ignore[union-attr]
    assert after == before  # replayed from the store: the same history, the same suggestion


def test_idle_sessions_leave_memory_without_a_request_to_notice(store: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from causalplan.assist import pool as pool_module
    from causalplan.assist.pool import SessionPool
    from causalplan.assist.serving import ServeLimits

    given_back: list[int] = []
    monkeypatch.setattr(pool_module, "give_back_memory", lambda: given_back.append(1))
    st = AssistStore(store)
    session = create_session(st, "wall_lamp", "troubleshooting", "greedy", seed=1)
    pool = SessionPool(st, ServeLimits(idle_s=0.2))
    pool.add(session)
    _wait_for(lambda: not pool.in_memory() and given_back, "the idle session stayed in memory")


# ----- requests sent slowly -----------------------------------------------------------------------------------
def _until_answered(sock: socket.socket, trickle: bytes = b"") -> bytes:
    """What the server sends before it closes the connection, sending ``trickle`` a byte at a time meanwhile."""
    sock.setblocking(False)
    got, sent = b"", 0
    deadline = time.monotonic() + WAIT_S
    while time.monotonic() < deadline:
        try:
            chunk = sock.recv(4096)
        except BlockingIOError:
            chunk = None
        if chunk == b"":
            return got
        if chunk:
            got += chunk
            continue
        if sent < len(trickle):
            sock.send(trickle[sent:sent + 1])
            sent += 1
        time.sleep(0.05)
    raise AssertionError(f"the connection was still open after {WAIT_S} s (received {got[:80]!r})")


@contextmanager
def logged() -> Iterator[list[str]]:
    """Every record uvicorn's loggers (and asyncio's) write meanwhile, as one line each. Entered once the server
    is configured: uvicorn's logging configuration replaces the handlers its loggers had."""
    lines: list[str] = []

    class Keep(logging.Handler):
        def emit(self, record: logging.LogRecord) -> None:
            lines.append(record.getMessage() + (" (with a traceback)" if record.exc_info else ""))

    handler = Keep(level=logging.DEBUG)
    loggers = [logging.getLogger(n) for n in ("uvicorn", "uvicorn.error", "uvicorn.access", "asyncio")]
    for logger in loggers:
        logger.addHandler(handler)
    try:
        yield lines
    finally:
        for logger in loggers:
            logger.removeHandler(handler)


def test_a_connection_that_sends_no_request_is_answered_408_and_closed(store: Path) -> None:
    """It was held open for as long as the client liked (2,000 such connections: every one still open)."""
    from serve_helpers import serving

    with serving(store) as url:  # the default deadline for the headers
        with socket.create_connection(("127.0.0.1", int(url.rsplit(":", 1)[1]))) as sock:
            answer = _until_answered(sock)
    assert answer.startswith(b"HTTP/1.1 408 Request Timeout\r\n"), answer
    assert b"the request's headers did not arrive within" in answer


def test_headers_and_bodies_sent_slowly_are_answered_408_and_closed(store: Path) -> None:
    from serve_helpers import server

    from causalplan.assist.serving import ServeLimits

    limits = ServeLimits(header_s=1, body_s=1)
    with server(store, limits=limits) as (url, srv), logged() as log_lines:
        port = int(url.rsplit(":", 1)[1])
        with socket.create_connection(("127.0.0.1", port)) as slow_headers:
            slow_headers.sendall(b"GET / HTTP/1.1\r\nHost: 127.0.0.1\r\n")
            headers = _until_answered(slow_headers, b"X-Slow: " + b"a" * 10_000)
        with socket.create_connection(("127.0.0.1", port)) as slow_body:
            slow_body.sendall(b"POST /sessions HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Length: 5000\r\n"
                              b"Content-Type: application/x-www-form-urlencoded\r\n\r\nobject=wall")
            body = _until_answered(slow_body, b"_lamp" * 1000)
        with httpx.Client(base_url=url) as client:  # a person's requests, on one connection: served
            assert [client.get("/healthz").text for _ in range(3)] == ["ok"] * 3
        _wait_for(lambda: not srv.server_state.tasks, "the requests were never done")
    assert headers.startswith(b"HTTP/1.1 408 ") and b"the request's headers did not arrive within 1 s" in headers
    assert body.startswith(b"HTTP/1.1 408 ") and b"the request's body did not arrive within 1 s" in body
    assert AssistStore(store).sessions() == []
    assert log_lines == []  # nothing logged: a line each would let a client fill the log


# ----- ids Python cannot convert, clients that leave ------------------------------------------------------------
def test_a_session_id_of_5000_digits_is_a_404_not_a_500(client: TestClient, store: Path) -> None:
    digits = "1" * 5000
    for page in (client.get(f"/sessions/{digits}"),
                 client.post(f"/sessions/{digits}/answer", data={"answer": "n", "revision": "1"})):
        assert page.status_code == 404 and "Traceback" not in page.text
        assert f"no session {'1' * 20}… (5,000 digits)" in page.text
    assert client.get(f"/sessions/{digits}/state").json() == {"working": False}
    assert client.get("/sessions/" + "0" * 5000 + "1").status_code == 404  # leading zeros: session 1, not stored
    assert client.get(f"/sessions/{'9' * 19}").status_code == 404  # past 2^63 − 1, but few digits: as before
    assert AssistStore(store).sessions() == []


def test_a_client_that_leaves_in_the_middle_of_its_body_logs_nothing(store: Path) -> None:
    """Each one logged a whole traceback (2,000 dropped requests: 6.75 MB of log)."""
    from serve_helpers import server

    with server(store) as (url, srv), logged() as log_lines:
        port = int(url.rsplit(":", 1)[1])
        for path in ("/sessions", "/sessions/1/answer") * 5:
            with socket.create_connection(("127.0.0.1", port)) as sock:
                sock.sendall(f"POST {path} HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: multipart/form-data; "
                             "boundary=x\r\nContent-Length: 100000\r\n\r\n".encode()
                             + b'--x\r\nContent-Disposition: form-data; name="object"\r\n\r\nwall')
                _wait_for(lambda: srv.server_state.tasks, "the request was never taken up")
        _wait_for(lambda: not srv.server_state.tasks and not srv.server_state.connections,
                  "the dropped requests were never done")
        assert httpx.get(f"{url}/healthz").text == "ok"
    assert log_lines == []
    assert AssistStore(store).sessions() == []
