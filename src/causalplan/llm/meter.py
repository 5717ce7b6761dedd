"""What LLM requests cost, and the budget they are sent under (``--max-cost``, ``--max-tokens``, ``--max-calls``).

Only requests that are *sent* reach the meter: :class:`MeteredBackend` sits below the response cache (whose
hits and whose waits on an identical request in flight are free, :mod:`causalplan.llm.cache`) and above the
retries' single attempts, so every answered request is counted once, as paid, with its token counts and its
cost from the price table (:mod:`causalplan.llm.pricing`), and a refused attempt (a 429, a server error, a
malformed answer) is counted as nothing.

The meter keeps what was paid in a :class:`Ledger`: the results store for a grid (every run and worker of
the experiment on that store shares it: :class:`causalplan.experiments.budget.StoreLedger`), or memory for
``causalplan run``. Before a request is sent, :meth:`Meter.admit` checks

    paid (the ledger: every process) + in flight (this process's admitted, unanswered requests) + this request

against each limit: calls count 1 a request; tokens and USD count the request's prompt tokens (counted
before sending, :mod:`causalplan.llm.tokens`) plus its expected completion — the mean completion of the
requests paid so far, or the request's whole answer limit before any was paid. A request that would pass a
limit on what is paid alone raises :class:`~causalplan.errors.BudgetExhausted` and is not sent; one that
would pass it only with what the requests in flight were expected to cost waits for them to land (they often
cost less) and is looked at again. So the budget is passed by at most what the requests already in flight
(in every process) cost beyond their estimates.

One meter per process (:func:`install_meter`, :func:`current_meter`); without one installed, a meter with no
limits and a memory ledger counts what this process paid.
"""

from __future__ import annotations

import os
import socket
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

from causalplan.errors import BudgetExhausted, ConfigError
from causalplan.run_options import DEFAULT_BUDGET, BudgetOptions

from .backends.base import LLMBackend, LLMRequest, LLMResponse, remaining_s
from .pricing import FREE_BACKENDS, PriceTable, no_price_hint, usd
from .tokens import counter_of
from .wrappers import Wrapper


@dataclass(frozen=True)
class Spend:
    """Totals of paid requests: calls and tokens (``cached_prompt_tokens`` and ``reasoning_tokens`` are parts of
    the prompt and completion tokens), USD (``unpriced``: calls whose model has no price, not in ``cost_usd``),
    and how many calls' counts were estimated (the server reported none)."""

    calls: int = 0
    prompt_tokens: int = 0
    cached_prompt_tokens: int = 0
    completion_tokens: int = 0
    reasoning_tokens: int = 0
    cost_usd: float = 0.0
    unpriced: int = 0
    estimated: int = 0

    @property
    def tokens(self) -> int:
        return self.prompt_tokens + self.completion_tokens

    def __add__(self, other: Spend) -> Spend:
        return Spend(*(getattr(self, f) + getattr(other, f) for f in _SPEND_FIELDS))

    def __sub__(self, other: Spend) -> Spend:
        return Spend(*(getattr(self, f) - getattr(other, f) for f in _SPEND_FIELDS))

    def to_json(self) -> dict[str, Any]:
        return {f: getattr(self, f) for f in _SPEND_FIELDS} | {"tokens": self.tokens}


_SPEND_FIELDS = ("calls", "prompt_tokens", "cached_prompt_tokens", "completion_tokens", "reasoning_tokens", "cost_usd",
                 "unpriced", "estimated")


@dataclass(frozen=True)
class PaidRequest:
    """One answered request, as the ledger keeps it. ``key``: the response-cache key of the request (what makes
    two requests the same); ``cost_usd`` None: no price known."""

    key: str
    backend: str
    model: str
    server_model: str | None
    prompt_tokens: int
    cached_prompt_tokens: int
    completion_tokens: int
    reasoning_tokens: int
    cost_usd: float | None
    estimated: bool
    host: str = field(default_factory=socket.gethostname)
    pid: int = field(default_factory=os.getpid)
    at: float = field(default_factory=time.time)

    def spend(self) -> Spend:
        return Spend(1, self.prompt_tokens, self.cached_prompt_tokens, self.completion_tokens, self.reasoning_tokens,
                     self.cost_usd or 0.0, int(self.cost_usd is None), int(self.estimated))


class Ledger(Protocol):
    """Where paid requests are kept (the results store, or memory)."""

    def paid(self) -> Spend:
        """Everything paid so far (by every process sharing the ledger)."""
        ...

    def record(self, entry: PaidRequest) -> None:
        ...


class MemoryLedger:
    """A ledger of this process alone (``causalplan run``; a grid without a store ledger)."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._total = Spend()
        self.entries: list[PaidRequest] = []

    def paid(self) -> Spend:
        with self._lock:
            return self._total

    def record(self, entry: PaidRequest) -> None:
        with self._lock:
            self._total = self._total + entry.spend()
            self.entries.append(entry)


@dataclass(frozen=True)
class Ticket:
    """An admitted request: what it was expected to cost (counted as in flight until it is answered or dropped)."""

    id: int
    tokens: int
    cost_usd: float


class Meter:
    """Counts what LLM requests cost and refuses those that would pass the budget (see the module docstring).

    ``refresh_s``: how long the ledger's total is taken as it was (a store is read again after that; what this
    process paid meanwhile is added as it is paid)."""

    def __init__(self, ledger: Ledger | None = None, budget: BudgetOptions = DEFAULT_BUDGET,
                 prices: PriceTable | None = None, *, refresh_s: float = 0.5):
        self.ledger: Ledger = ledger if ledger is not None else MemoryLedger()
        self.budget = budget
        self.prices = prices if prices is not None else PriceTable()
        self.refresh_s = refresh_s
        self._lock = threading.Lock()
        self._cond = threading.Condition(self._lock)  # a request in flight landed (admit waits for it)
        # Held while the ledger is read and a request admitted, and while a paid request is recorded and leaves the
        # requests in flight: a request that lands between an admission's reading of what is paid and its count of
        # what is in flight would be in neither, and a call budget let one call too many through (taken before
        # ``_lock``, never after).
        self._ledger_lock = threading.RLock()
        self._in_flight: dict[int, Ticket] = {}
        self._next = 0
        self._seen: Spend | None = None  # the ledger's total when last read
        self._seen_at = 0.0
        self._since = Spend()  # paid by this process since then
        self.this_process = Spend()  # paid by this process since the meter was made

    # ----- reading -----------------------------------------------------------------------
    def paid(self, *, fresh: bool = False) -> Spend:
        """What the ledger holds (read again when older than ``refresh_s``, or ``fresh``), this process's latest included."""
        with self._ledger_lock:  # no request recorded between the ledger's read and ``_since``'s reset
            now = time.monotonic()
            if fresh or self._seen is None or now - self._seen_at >= self.refresh_s:
                total = self.ledger.paid()
                with self._lock:
                    self._seen, self._seen_at, self._since = total, now, Spend()
            with self._lock:
                assert self._seen is not None
                return self._seen + self._since

    def in_flight(self) -> tuple[int, int, float]:
        """(requests, expected tokens, expected USD) admitted and not yet answered in this process."""
        with self._lock:
            tickets = list(self._in_flight.values())
        return len(tickets), sum(t.tokens for t in tickets), sum(t.cost_usd for t in tickets)

    def price_known(self, backend: str, model: str) -> bool:
        return backend in FREE_BACKENDS or self.prices.lookup(model) is not None

    # ----- admitting and settling --------------------------------------------------------
    def admit(self, backend: LLMBackend, requests: Sequence[LLMRequest]) -> Ticket:
        """Admit the request(s) of one exchange (``n = k`` samples are one exchange) or raise :class:`BudgetExhausted`.

        A request that would pass a limit only because of what the requests in flight were expected to cost waits
        for them to land (they may cost less: an answer shorter than its limit) and is looked at again; one that
        would pass it on what is paid alone is refused at once."""
        if not self.budget.limited:  # nothing to check: no prompt counted, no ledger read on every request
            with self._cond:
                self._next += 1
                ticket = Ticket(self._next, 0, 0.0)
                self._in_flight[ticket.id] = ticket
                return ticket
        prompt = counter_of(backend).count(requests[0].messages) if requests else 0
        answer_limit = max((r.settings.max_tokens or backend.capabilities.max_tokens for r in requests), default=0)
        if self.budget.max_cost is not None and not self.price_known(backend.name, backend.model):
            raise ConfigError(f"--max-cost: {no_price_hint(backend.model)}")
        fresh = False
        while True:
            with self._ledger_lock:  # what is paid and what is in flight, seen at one moment
                paid = self.paid(fresh=fresh)
                mean = paid.completion_tokens / paid.calls if paid.calls else None
                completion = len(requests) * (round(mean) if mean is not None else answer_limit)
                tokens = prompt + completion
                cost = self._cost(backend.name, backend.model, prompt, completion, 0) or 0.0
                with self._cond:
                    flying = list(self._in_flight.values())
                    reason = self._over(paid, flying, tokens, cost)
                    if reason is None:
                        self._next += 1
                        ticket = Ticket(self._next, tokens, cost)
                        self._in_flight[ticket.id] = ticket
                        return ticket
                    left = remaining_s()
                    if not flying or self._over(paid, [], tokens, cost) is not None or (left is not None and left <= 0):
                        raise self._exhausted(reason, len(flying))
                    waiting_for = set(self._in_flight)
            with self._cond:  # until one of those in flight lands, then again
                if waiting_for <= set(self._in_flight):
                    self._cond.wait(min(1.0, left) if left is not None else 1.0)
            fresh = True

    def _over(self, paid: Spend, flying: Sequence[Ticket], tokens: int, cost: float) -> str | None:
        """What a request of ``tokens`` / ``cost`` would pass with ``paid`` and ``flying`` (None: nothing)."""
        b = self.budget
        if b.max_calls is not None and paid.calls + len(flying) + 1 > b.max_calls:
            return f"{paid.calls:,} of {b.max_calls:,} calls sent"
        if b.max_tokens is not None and paid.tokens + sum(t.tokens for t in flying) + tokens > b.max_tokens:
            return f"{paid.tokens:,} of {b.max_tokens:,} tokens used (the next request: ~{tokens:,})"
        if b.max_cost is not None and paid.cost_usd + sum(t.cost_usd for t in flying) + cost > b.max_cost:
            return f"{usd(paid.cost_usd)} of {usd(b.max_cost)} spent (the next request: ~{usd(cost)})"
        return None

    def _exhausted(self, what: str, flying: int) -> BudgetExhausted:
        many = flying != 1
        tail = f" ({flying} request{'s' if many else ''} in flight {'finish' if many else 'finishes'})" if flying else ""
        return BudgetExhausted(f"budget reached: {what}{tail}")

    def _cost(self, backend: str, model: str, prompt: int, completion: int, cached: int | None) -> float | None:
        if backend in FREE_BACKENDS:
            return 0.0
        price = self.prices.lookup(model)
        return None if price is None else price.cost(prompt, completion, cached)

    def drop(self, ticket: Ticket) -> None:
        """The admitted request was not answered (a fault), or it is paid and recorded: it is no longer in flight."""
        with self._cond:
            self._in_flight.pop(ticket.id, None)
            self._cond.notify_all()

    def settle(self, ticket: Ticket, backend: LLMBackend, keys: Sequence[str],
               responses: Sequence[LLMResponse]) -> list[LLMResponse]:
        """The admitted exchange was answered: each response paid, recorded in the ledger, with its ``cost_usd``."""
        with self._ledger_lock:  # recorded and no longer in flight at one moment (see ``__init__``)
            return self._settle(ticket, backend, keys, responses)

    def _settle(self, ticket: Ticket, backend: LLMBackend, keys: Sequence[str],
                responses: Sequence[LLMResponse]) -> list[LLMResponse]:
        out: list[LLMResponse] = []
        try:
            for key, r in zip(keys, responses, strict=True):
                cost = self._cost(backend.name, backend.model, r.prompt_tokens, r.completion_tokens, r.cached_prompt_tokens)
                entry = PaidRequest(key, backend.name, backend.model, r.model or None, r.prompt_tokens,
                                    int(r.cached_prompt_tokens or 0), r.completion_tokens, int(r.reasoning_tokens or 0),
                                    cost, r.usage_estimated)
                self.ledger.record(entry)
                with self._lock:
                    self._since = self._since + entry.spend()
                    self.this_process = self.this_process + entry.spend()
                out.append(r.model_copy(update={"cost_usd": cost, "cache_hit": False}))
        finally:
            self.drop(ticket)
        return out


_METER: Meter | None = None
_METER_LOCK = threading.Lock()


def install_meter(meter: Meter | None) -> Meter | None:
    """Make ``meter`` this process's (None: back to the default); returns the one it replaces."""
    global _METER
    with _METER_LOCK:
        previous, _METER = _METER, meter
    return previous


def current_meter() -> Meter:
    """This process's meter (one with no limits and a memory ledger until one is installed)."""
    global _METER
    with _METER_LOCK:
        if _METER is None:
            _METER = Meter()
        return _METER


class MeteredBackend(Wrapper):
    """Sends each request through the process's meter (:func:`current_meter`): admitted or refused before it is
    sent, paid when answered. ``key``: the response-cache key of a request (what the ledger records)."""

    def __init__(self, inner: LLMBackend):
        super().__init__(inner)
        self.key_of: Callable[[LLMRequest], str] | None = None  # the cache key (set by wrap_backend with a cache)

    def key(self, request: LLMRequest) -> str:
        if self.key_of is not None:
            return self.key_of(request)
        from .cache import cache_key

        return cache_key(self.name, self.model, request, self.identity)

    def generate(self, request: LLMRequest) -> LLMResponse:
        return self._metered([request], lambda: [self.inner.generate(request)])[0]

    def generate_many(self, requests: list[LLMRequest]) -> list[LLMResponse]:
        from .sampling import generate_many

        return self._metered(requests, lambda: generate_many(self.inner, requests))

    def _metered(self, requests: list[LLMRequest], call: Any) -> list[LLMResponse]:
        meter = current_meter()
        ticket = meter.admit(self.inner, requests)
        try:
            responses = call()
        except BaseException:
            meter.drop(ticket)
            raise
        return meter.settle(ticket, self.inner, [self.key(r) for r in requests], responses)


__all__ = ["Ledger", "MemoryLedger", "Meter", "MeteredBackend", "PaidRequest", "Spend", "Ticket", "current_meter",
           "install_meter"]
