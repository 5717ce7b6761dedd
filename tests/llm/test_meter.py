"""The spend meter: what is paid (and only that), the budget checked before each request against what is paid
plus what is in flight, the price table, and the endpoint's rate limiter."""

from __future__ import annotations

import threading
import time

import pytest

from causalplan.errors import BudgetExhausted, ConfigError, TransientBackendError
from causalplan.llm import LLMRequest, LLMResponse, Message
from causalplan.llm import ratelimit as rl
from causalplan.llm.backends.base import Backend, GenerationSettings
from causalplan.llm.meter import MemoryLedger, Meter, MeteredBackend, install_meter
from causalplan.llm.pricing import SHIPPED, Price, PriceTable, parse_price, price_table, usd
from causalplan.llm.resolve import wrap_backend
from causalplan.llm.tokens import ESTIMATE, counter_for, counter_of
from causalplan.run_options import BudgetOptions, RateOptions

REQ = LLMRequest(messages=(Message(role="user", content="x" * 400),), settings=GenerationSettings(max_tokens=50))


class Counting(Backend):
    name, model = "openai", "gpt-4o"

    def __init__(self, delay_s: float = 0.0, completion: int = 20):
        self.calls, self.delay_s, self.completion = 0, delay_s, completion

    def generate(self, request: LLMRequest) -> LLMResponse:
        self.calls += 1
        time.sleep(self.delay_s)
        return LLMResponse(text=f"answer {self.calls} {request.sample_index}", prompt_tokens=100,
                           completion_tokens=self.completion, cached_prompt_tokens=40)


@pytest.fixture
def meter():
    def make(**budget):
        m = Meter(MemoryLedger(), BudgetOptions(**{"max_cost": None, "max_tokens": None, "max_calls": None, **budget}))
        install_meter(m)
        return m

    yield make
    install_meter(None)


def _req(i: int) -> LLMRequest:
    return REQ.model_copy(update={"sample_index": i})


def test_price_arithmetic_and_lookup():
    gpt4o = SHIPPED["gpt-4o"]
    # 1,000 prompt tokens of which 400 cached, 200 completion: (600·2.50 + 400·1.25 + 200·10) / 10^6
    assert gpt4o.cost(1000, 200, 400) == pytest.approx((600 * 2.5 + 400 * 1.25 + 200 * 10) / 1e6)
    table = PriceTable()
    assert table.lookup("gpt-4o-2024-08-06") is gpt4o and table.lookup("openai/GPT-4o") is gpt4o
    assert table.lookup("gpt-4o-mini") is SHIPPED["gpt-4o-mini"] != gpt4o
    assert table.lookup("deepseek-reasoner") is SHIPPED["deepseek-r1"] and table.lookup("fake") is None
    assert parse_price("fake=1,2") == ("fake", Price(1.0, 2.0, None, "given"))
    assert price_table(["gpt-4o=1,2,0.5"]).lookup("gpt-4o") == Price(1.0, 2.0, 0.5, "given")
    assert usd(0.0042) == "$0.0042" and usd(12.345) == "$12.35" and usd(0) == "$0.00"


@pytest.mark.parametrize("text, fragment", [
    ("gpt-4o", "give MODEL=IN,OUT"), ("gpt-4o=1", "give MODEL=IN,OUT"), ("gpt-4o=a,2", "'a' is not a number"),
    ("gpt-4o=-1,2", "must be a number ≥ 0"), ("=1,2", "give MODEL=IN,OUT"), ("m=1,2,3,4", "give MODEL=IN,OUT"),
    ("m=1,nan", "must be a number ≥ 0"),
])
def test_a_bad_price_is_one_line(text, fragment):
    with pytest.raises(ConfigError, match=fragment) as info:
        parse_price(text)
    assert "\n" not in str(info.value)


def test_the_call_budget_is_never_passed(meter):
    m = meter(max_calls=3)
    inner = Counting()
    backend = MeteredBackend(inner)
    for i in range(3):
        backend.generate(_req(i))
    with pytest.raises(BudgetExhausted, match="3 of 3 calls"):
        backend.generate(_req(3))
    assert inner.calls == 3 and m.paid().calls == 3  # the 4th was not sent


def test_requests_in_flight_count_against_the_budget(meter):
    """Two requests at once with room for one: the second waits for the first to land (it may fail, and then cost
    nothing), then is refused — it would have passed the budget had both been sent."""
    meter(max_calls=1)
    inner = Counting(delay_s=0.5)
    backend = MeteredBackend(inner)
    t = threading.Thread(target=backend.generate, args=(_req(0),))
    t.start()
    time.sleep(0.1)
    t0 = time.monotonic()
    with pytest.raises(BudgetExhausted, match=r"1 of 1 calls sent$"):
        backend.generate(_req(1))
    assert time.monotonic() - t0 >= 0.3  # it waited for the first to land
    t.join()
    assert inner.calls == 1


def test_a_request_that_lands_while_another_is_admitted_is_counted_once(meter):
    """The budget's race: a request in flight is paid and leaves the requests in flight while another request is being
    admitted — between the admission's reading of the ledger and its count of what is in flight. It must be counted
    in one of the two (it was in neither, and a grid with ``--max-calls 7`` paid 8 calls)."""
    m = meter(max_calls=1)
    backend = Counting()
    first = m.admit(backend, [_req(0)])  # in flight: the budget's one call
    read, landed = threading.Event(), threading.Event()

    class Slow(MemoryLedger):
        def paid(self):
            total = super().paid()  # what is paid now: nothing
            read.set()  # the first lands now, if it can
            landed.wait(0.5)  # (it cannot while this admission holds the ledger: the wait runs out)
            return total

    m.ledger = Slow()

    def land() -> None:
        read.wait(5)
        m.settle(first, backend, ["k0"], [LLMResponse(text="a", prompt_tokens=100, completion_tokens=20)])
        landed.set()

    t = threading.Thread(target=land)
    t.start()
    with pytest.raises(BudgetExhausted, match=r"1 of 1 calls sent"):
        m.admit(backend, [_req(1)])
    t.join()
    assert m.paid(fresh=True).calls == 1 and m.in_flight()[0] == 0


def test_a_request_waiting_on_one_in_flight_goes_when_that_one_fails(meter):
    m = meter(max_calls=1)

    class FailsFirst(Counting):
        def generate(self, request):
            self.calls += 1
            time.sleep(0.4)
            if self.calls == 1:
                raise TransientBackendError("overloaded")
            return LLMResponse(text="answer", prompt_tokens=100, completion_tokens=20)

    inner = FailsFirst()
    backend = MeteredBackend(inner)
    errors: list = []

    def first() -> None:
        try:
            backend.generate(_req(0))
        except TransientBackendError as exc:
            errors.append(exc)

    t = threading.Thread(target=first)
    t.start()
    time.sleep(0.1)
    assert not backend.generate(_req(1)).cache_hit  # admitted once the first failed (unpaid)
    t.join()
    assert inner.calls == 2 and m.paid().calls == 1 and len(errors) == 1


def test_the_cost_budget_is_not_stopped_by_the_answer_limits_of_requests_in_flight(meter):
    """Eight requests at once, each reserved at its whole answer limit (nothing paid yet to take a mean from): the
    reservations pass the budget, the answers are short. They wait for the first to land and go: the run spends
    the budget instead of stopping at a fraction of it."""
    m = meter(max_cost=0.004)
    m.prices = PriceTable()
    inner = Counting(delay_s=0.3, completion=5)
    backend = MeteredBackend(inner)
    threads = [threading.Thread(target=lambda i=i: _quiet(backend.generate, _req(i))) for i in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(30)
    paid = m.paid()
    # each: (60 · 2.5 + 40 · 1.25 + 5 · 10) / 10^6 = $0.00025; reserved at first: prompt + 50 answer tokens ≈ $0.0008
    assert paid.calls == 8 and paid.cost_usd <= 0.004 and inner.calls == 8


def _quiet(fn, *args):
    try:
        fn(*args)
    except BudgetExhausted:
        pass


def test_the_cost_budget_counts_prompt_and_expected_completion(meter):
    m = meter(max_cost=0.001)
    m.prices = PriceTable()
    inner = Counting()
    backend = MeteredBackend(inner)
    paid = backend.generate(_req(0))
    # paid: 60 · 2.5 + 40 · 1.25 + 20 · 10 per 10^6
    assert paid.cost_usd == pytest.approx((60 * 2.5 + 40 * 1.25 + 20 * 10) / 1e6) and not paid.cache_hit
    # the next: 100 prompt tokens (400 characters, estimated: gpt-4o's tokenizer counts the real ones) + the mean
    # completion so far (20)
    n = 2
    while True:
        try:
            backend.generate(_req(n))
            n += 1
        except BudgetExhausted:
            break
    spent = m.paid().cost_usd
    assert spent <= 0.001 and inner.calls == n - 1
    assert spent + m.paid().cost_usd / m.paid().calls > 0.001 * 0.99  # it stopped when one more would pass


def test_a_cost_budget_without_a_price_is_one_line(meter):
    m = meter(max_cost=1.0)
    inner = Counting()
    inner.model = "my-model"
    with pytest.raises(ConfigError, match="no price for my-model"):
        MeteredBackend(inner).generate(_req(0))
    assert inner.calls == 0 and m.paid().calls == 0


def test_cache_hits_pay_nothing_and_a_token_budget_counts_only_what_is_sent(meter, tmp_path):
    inner = Counting()
    prompt = counter_of(inner).count(REQ.messages)  # gpt-4o's own tokenizer: o200k_base
    assert prompt == counter_for("gpt-4o").count(REQ.messages) and counter_of(inner).exact
    # room for the first request (prompt + its answer limit, 50) and 119 more: the second (prompt + the mean
    # completion paid so far, 20) would need prompt + 20
    m = meter(max_tokens=120 + prompt + 20 - 1)
    backend = wrap_backend(inner, cache_path=tmp_path / "c.sqlite", retries=1, step_timeout_s=None)
    backend.generate(_req(0))
    for _ in range(5):
        assert backend.generate(_req(0)).cache_hit  # free, and not refused
    assert m.paid().calls == 1 and m.paid().tokens == 120 and inner.calls == 1
    with pytest.raises(BudgetExhausted, match=r"120 of .* tokens used"):
        backend.generate(_req(1))
    assert inner.calls == 1
    m.budget = BudgetOptions(max_cost=None, max_tokens=120 + prompt + 20, max_calls=None)
    assert not backend.generate(_req(1)).cache_hit and inner.calls == 2  # exactly enough room


def test_the_meter_counts_what_the_server_answered_not_what_was_refused(meter, tmp_path):
    m = meter()

    class Refusing(Counting):
        def generate(self, request):
            self.calls += 1
            if self.calls == 1:
                raise TransientBackendError("overloaded")
            return super().generate(request)

    inner = Refusing()
    backend = wrap_backend(inner, cache_path=tmp_path / "c.sqlite", retries=2, step_timeout_s=None)
    backend.inner.base_delay_s = 0.0  # the retrier
    answer = backend.generate(_req(0))
    assert inner.calls == 3 and m.paid().calls == 1 and answer.attempts == 2  # the refused attempt cost nothing


# ----- the endpoint limiter ------------------------------------------------------------------
def _rates(**kw) -> RateOptions:
    return RateOptions(**{"llm_concurrency": 8, "rpm": None, "tpm": None, **kw})


def test_a_429_halves_the_window_once_a_round_and_answers_grow_it_back():
    lim = rl.EndpointLimiter(_rates())
    slots = [lim.acquire() for _ in range(8)]
    assert lim.active == 8 and lim.window == 8
    lim.release(slots[0], rate_limited=True)
    assert lim.window == 4  # halved
    lim.release(slots[1], rate_limited=True)
    assert lim.window == 4  # the same round: already acted on
    for s in slots[2:]:
        lim.release(s)
    # below the refused window (8) it grows by one an answer, up to 7, then one a round of answers
    for _ in range(3):
        lim.release(lim.acquire())
    assert lim.window == 7
    for _ in range(7):
        lim.release(lim.acquire())
    assert lim.window == 8
    fresh = lim.acquire()
    lim.release(fresh, rate_limited=True)  # a new round: halved again
    assert lim.window == 4 and lim.halvings == 2


def test_a_429s_retry_after_holds_every_thread(monkeypatch):
    lim = rl.EndpointLimiter(_rates())
    first = lim.acquire()
    lim.release(first, rate_limited=True, retry_after_s=0.5)
    t0 = time.monotonic()
    lim.release(lim.acquire())  # another thread's next request waits for it
    assert time.monotonic() - t0 >= 0.45


def test_requests_per_minute(monkeypatch):
    monkeypatch.setattr(rl, "MINUTE_S", 0.6)
    lim = rl.EndpointLimiter(_rates(rpm=2))
    t0 = time.monotonic()
    for _ in range(3):
        lim.release(lim.acquire())
    assert time.monotonic() - t0 >= 0.55  # the third waited for the first to leave the window


def test_no_slot_within_the_step_budget_is_a_transient_fault():
    from causalplan.llm.backends.base import step_deadline

    lim = rl.EndpointLimiter(_rates(llm_concurrency=1))
    held = lim.acquire()
    with step_deadline(0.3), pytest.raises(TransientBackendError, match="no slot"):
        lim.acquire()
    lim.release(held)


def test_llm_concurrency_bounds_the_requests_at_the_endpoint(tmp_path):
    from fake_server import fake_server

    from causalplan.llm.backends.openai_compat import OpenAICompatBackend

    rl.install_rates(_rates(llm_concurrency=3))
    try:
        with fake_server("ok", latency_s=(0.3, 0.3), max_requests=10**6) as srv:
            backend = wrap_backend(OpenAICompatBackend("fake", base_url=srv.url), cache=False, retries=2)
            threads = [threading.Thread(target=backend.generate, args=(_req(i),)) for i in range(12)]
            for t in threads:
                t.start()
            for t in threads:
                t.join(30)
            assert sum(srv.answered.values()) == 12 and srv.peak_concurrent == 3 and srv.refused_429 == 0
    finally:
        rl.install_rates(rl.DEFAULT_RATES)
        rl._LIMITERS.clear()


def test_the_estimate_is_labelled():
    assert not ESTIMATE.exact and "estimate" in ESTIMATE.how


@pytest.mark.parametrize("header", ["ms", "seconds", "date"])
def test_a_429_storm_holds_the_whole_endpoint_for_its_retry_after(header, tmp_path):
    """Every request of a storm is refused until the server's wait is over: the threads wait it out together
    (one halving, one hold a round) instead of each hammering the server, then all are answered."""
    import email.utils

    from fake_server import fake_server

    from causalplan.llm.backends.openai_compat import OpenAICompatBackend

    rl._LIMITERS.clear()
    kwargs = {"ms": {"retry_after_ms": "800"}, "seconds": {"retry_after": "1"},
              "date": {"retry_after": email.utils.formatdate(time.time() + 2, usegmt=True)}}[header]
    # gather: the window's requests (the default 4 of the six) are all sent before the first 429 comes back — one
    # round, on a machine of any load
    window = rl.RateOptions().llm_concurrency
    with fake_server(["rate-limited"] * 3 + ["ok"], max_requests=10**6, gather=window, **kwargs) as srv:
        backend = wrap_backend(OpenAICompatBackend("fake", base_url=srv.url), cache=False, retries=5)
        t0 = time.monotonic()
        threads = [threading.Thread(target=backend.generate, args=(_req(i),)) for i in range(6)]
        for t in threads:
            t.start()
        for t in threads:
            t.join(60)
        took = time.monotonic() - t0
        assert sum(srv.answered.values()) == 6
        assert srv.chat_calls <= 6 + 3  # the three refused, then every request once
    assert took >= 0.7  # held for the server's wait (a date: rounded to whole seconds by the header)
    limiter = rl.limiter_for(next(iter(rl._LIMITERS)))
    assert limiter.rate_limited == 3 and limiter.halvings == 1
    rl._LIMITERS.clear()


def test_a_reset_connection_is_retried(tmp_path):
    from fake_server import fake_server

    from causalplan.llm.backends.openai_compat import OpenAICompatBackend

    with fake_server(["reset", "ok"]) as srv:
        backend = wrap_backend(OpenAICompatBackend("fake", base_url=srv.url), cache=False, retries=3)
        backend.inner.base_delay_s = 0.0
        answer = backend.generate(_req(0))
        assert srv.chat_calls == 2 and answer.attempts == 2 and answer.rate_limited == 0
