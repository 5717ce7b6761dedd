"""Identical requests in flight together are sent once (threads of one process, and processes sharing one cache
file), a retry looks in the cache first, and a sender that failed or died leaves the request to the next caller."""

from __future__ import annotations

import json
import os
import sqlite3
import subprocess
import sys
import threading
import time
from pathlib import Path

from fake_server import fake_server

from causalplan.errors import TransientBackendError
from causalplan.llm import LLMRequest, LLMResponse, Message, ResponseCache
from causalplan.llm.backends.base import Backend
from causalplan.llm.backends.openai_compat import OpenAICompatBackend
from causalplan.llm.cache import MAX_FLIGHT_S, CachedBackend
from causalplan.llm.resolve import wrap_backend
from causalplan.processes import host_id

REQ = LLMRequest(messages=(Message(role="user", content="which part first?"),))
HERE = Path(__file__).resolve().parent


class Slow(Backend):
    """Answers after ``delay_s``, counting its calls; the first ``fail`` calls raise a transient fault."""

    name, model = "slow", "m"

    def __init__(self, delay_s: float = 0.4, fail: int = 0):
        self.delay_s, self.fail, self.calls = delay_s, fail, 0
        self._lock = threading.Lock()

    def generate(self, request: LLMRequest) -> LLMResponse:
        with self._lock:
            self.calls += 1
            n = self.calls
        time.sleep(self.delay_s)
        if n <= self.fail:
            raise TransientBackendError("overloaded")
        return LLMResponse(text=f"answer {n}", prompt_tokens=10, completion_tokens=3)


def _together(fn, n: int) -> list:
    """``fn()`` in ``n`` threads started together; their results (or exceptions) in order."""
    out: list = [None] * n
    barrier = threading.Barrier(n)

    def run(i: int) -> None:
        barrier.wait()
        try:
            out[i] = fn()
        except Exception as exc:
            out[i] = exc

    threads = [threading.Thread(target=run, args=(i,)) for i in range(n)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(30)
    return out


def test_identical_requests_in_flight_together_are_sent_once(tmp_path):
    inner = Slow()
    cached = CachedBackend(inner, ResponseCache(tmp_path / "c.sqlite"))
    answers = _together(lambda: cached.generate(REQ), 6)
    assert inner.calls == 1  # without single flight: 6 (every thread missed the cache at once)
    assert {a.text for a in answers} == {"answer 1"}
    assert sorted(a.cache_hit for a in answers) == [False] + [True] * 5  # the others paid nothing
    assert all(a.cost_usd == 0.0 for a in answers if a.cache_hit)
    with sqlite3.connect(tmp_path / "c.sqlite") as db:
        assert db.execute("SELECT COUNT(*) FROM inflight").fetchone() == (0,)  # nothing left in flight
        assert db.execute("SELECT COUNT(*), SUM(cache_hit) FROM calls").fetchone() == (6, 5)


def test_a_sender_that_fails_leaves_the_request_to_the_next_caller(tmp_path):
    inner = Slow(delay_s=0.3, fail=1)
    cached = CachedBackend(inner, ResponseCache(tmp_path / "c.sqlite"))
    results = _together(lambda: cached.generate(REQ), 3)
    errors = [r for r in results if isinstance(r, Exception)]
    answers = [r for r in results if isinstance(r, LLMResponse)]
    assert len(errors) == 1 and isinstance(errors[0], TransientBackendError)  # the leader's own fault, for its retrier
    assert inner.calls == 2 and {a.text for a in answers} == {"answer 2"}  # one of the waiters led, once


def test_a_retry_looks_in_the_cache_first(tmp_path):
    """Episode A gets a server error and waits to retry (1 s); meanwhile episode B sends the same request and is
    answered; A's retry finds B's answer in the cache instead of paying for it again (with the retries below the
    cache, as before, A sent it a second time)."""
    with fake_server(["server-error", "ok"]) as srv:
        def stack():
            return wrap_backend(OpenAICompatBackend("fake", base_url=srv.url), cache_path=tmp_path / "c.sqlite",
                                retries=3)

        a, b = stack(), stack()
        box: dict = {}
        t = threading.Thread(target=lambda: box.setdefault("a", a.generate(REQ)))
        t.start()
        time.sleep(0.2)  # A's first attempt was refused; it is waiting to retry
        box["b"] = b.generate(REQ)
        t.join(10)
        assert srv.chat_calls == 2 and sum(srv.answered.values()) == 1  # one refused, one answered
    assert box["b"].cache_hit is False and box["a"].cache_hit is True
    assert box["a"].attempts == 2 and box["b"].attempts == 1  # the retrier's count, stamped on the answer


def test_a_request_left_in_flight_by_a_dead_process_is_not_waited_for(tmp_path):
    cache = ResponseCache(tmp_path / "c.sqlite")
    key = CachedBackend(Slow(), cache).key(REQ)
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    pid = int(dead.stdout)
    with sqlite3.connect(tmp_path / "c.sqlite") as db:
        db.execute("INSERT INTO inflight VALUES (?, ?, ?, ?, ?)",
                   (key, f"{host_id()}:{pid}.1", host_id(), pid, time.time()))
    inner = Slow(delay_s=0.0)
    t0 = time.monotonic()
    assert CachedBackend(inner, cache).generate(REQ).text == "answer 1"
    # taken over at once, not after MAX_FLIGHT_S (900 s): a tenth of it is far from both on a machine of any load
    assert inner.calls == 1 and time.monotonic() - t0 < MAX_FLIGHT_S / 10


CLIENT = """
import json, sys, time
sys.path.insert(0, sys.argv[3])
from causalplan.llm import LLMRequest, Message
from causalplan.llm.backends.openai_compat import OpenAICompatBackend
from causalplan.llm.resolve import wrap_backend
backend = wrap_backend(OpenAICompatBackend("fake", base_url=sys.argv[1]), cache_path=sys.argv[2], retries=2)
start = float(sys.argv[4])
time.sleep(max(0.0, start - time.time()))  # both processes ask at the same moment
r = backend.generate(LLMRequest(messages=(Message(role="user", content="which part first?"),)))
print(json.dumps({"text": r.text, "cache_hit": r.cache_hit}))
"""


def test_two_processes_on_one_cache_send_an_identical_request_once(tmp_path):
    cache = tmp_path / "c.sqlite"
    ResponseCache(cache).close()  # made (migrated) before the race
    with fake_server("ok", latency_s=(1.0, 1.0)) as srv:
        start = time.time() + 8.0  # both started and imported long before (if not, the late one is a plain hit)
        env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(HERE), os.environ.get("PYTHONPATH", "")])}
        procs = [subprocess.Popen([sys.executable, "-c", CLIENT, srv.url, str(cache), str(HERE), str(start)],
                                  stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env) for _ in range(2)]
        outs = [p.communicate(timeout=120) for p in procs]
        assert all(p.returncode == 0 for p in procs), [o[1][-500:] for o in outs]
        results = [json.loads(o[0]) for o in outs]
        assert sum(srv.answered.values()) == 1 and srv.chat_calls == 1  # without single flight across processes: 2
    assert sorted(r["cache_hit"] for r in results) == [False, True]
