"""How hard one process presses an HTTP LLM endpoint: requests in flight, requests and tokens per minute, and
the server's rate limit (HTTP 429) honoured by every thread.

One :class:`EndpointLimiter` per endpoint (the backend identity's ``endpoint``) per process, shared by every
planner and episode that sends to it (:func:`limiter_for`). Before a request is sent it takes a slot
(:meth:`EndpointLimiter.acquire`):

- **in flight**: at most ``window`` requests at once — ``llm_concurrency`` (:class:`~causalplan.run_options.RateOptions`)
  at first; **halved on a 429** (at most once per round of requests: a 429 answering a request sent before the
  last halving is news already acted on), and **grown back by one** after a run of answers without one, never
  above ``llm_concurrency``: after each answer up to one less than the window that was refused (it was fine
  before), after a run of ``window`` answers beyond (probing, one request more a round) — twice as long a run
  each time a probe was refused in a row (up to 64 rounds), so a server's fixed limit is probed ever more rarely;
- **Retry-After**: a 429's wait (seconds, milliseconds or an HTTP date:
  :func:`~causalplan.llm.backends.openai_compat.retry_after_s`; capped at
  :data:`~causalplan.llm.wrappers.MAX_RETRY_AFTER_S`) holds every new request to the endpoint, not only the
  one that got it — again once per round (the 429s of requests already in flight do not lengthen it);
- **rpm / tpm**: at most ``rpm`` requests and ``tpm`` tokens (the request's prompt tokens counted before
  sending, plus its expected completion) in any 60 s.

A request that cannot get a slot within its step's time budget (:func:`~causalplan.llm.backends.base.remaining_s`)
is a transient fault (the retrier then stops the step). The limits are this process's: two processes on one
endpoint press it twice as hard (each adapts to the 429s it gets).
"""

from __future__ import annotations

import logging
import threading
import time
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass

from causalplan.errors import TransientBackendError
from causalplan.run_options import DEFAULT_RATES, RateOptions
from causalplan.untrusted import printable

from .backends.base import LLMBackend, LLMRequest, LLMResponse, remaining_s
from .tokens import counter_of
from .wrappers import MAX_RETRY_AFTER_S, Wrapper

log = logging.getLogger("causalplan.llm")

#: The window of ``rpm`` and ``tpm``.
MINUTE_S = 60.0
#: The longest a request waits for a slot when it has no step deadline.
MAX_WAIT_S = 600.0


@dataclass(frozen=True)
class Slot:
    """A request's place in flight: its round (the halvings before it was sent) and its tokens."""

    round: int
    pause_round: int
    tokens: int


class EndpointLimiter:
    """The limits of one endpoint in this process (see the module docstring)."""

    def __init__(self, rates: RateOptions = DEFAULT_RATES, *, clock: object = time.monotonic, name: str = "LLM endpoint"):
        self.name = name
        self.rates = rates
        self.window = rates.llm_concurrency  # requests allowed in flight now
        self.active = 0
        self.run = 0  # answers since the last 429 or growth
        self.round = 0  # halvings so far
        self.pause_round = 0  # Retry-After holds so far
        self.paused_until = 0.0
        self.ceiling = rates.llm_concurrency  # below it a window is known to have been fine: regrown fast
        self.probe_rounds = 1  # rounds of answers before one more request is tried above the ceiling
        self.sent: deque[tuple[float, int]] = deque()  # (when, tokens) of the requests of the last minute
        self.clock = clock
        self._cond = threading.Condition()
        # what happened, for benchmarks and tests
        self.peak = 0
        self.rate_limited = 0
        self.halvings = 0

    def configure(self, rates: RateOptions) -> None:
        with self._cond:
            self.rates = rates
            self.window = min(max(self.window, 1), rates.llm_concurrency) if self.halvings else rates.llm_concurrency
            self._cond.notify_all()

    def _now(self) -> float:
        return float(self.clock())  # type: ignore[operator]

    def _wait_s(self, now: float, tokens: int) -> float | None:
        """Seconds until a slot may free up by time (None: when a request lands); 0: a slot is free now."""
        if now < self.paused_until:
            return self.paused_until - now
        if self.active >= self.window:
            return None
        while self.sent and now - self.sent[0][0] >= MINUTE_S:
            self.sent.popleft()
        rpm, tpm = self.rates.rpm, self.rates.tpm
        if rpm is not None and len(self.sent) >= rpm:
            return self.sent[0][0] + MINUTE_S - now
        if tpm is not None and self.sent and sum(t for _, t in self.sent) + tokens > tpm:
            return self.sent[0][0] + MINUTE_S - now
        return 0.0

    def acquire(self, tokens: int = 0) -> Slot:
        """Wait for a slot (see the module docstring); a :class:`TransientBackendError` past the step's time."""
        left = remaining_s()
        end = self._now() + (MAX_WAIT_S if left is None else max(left, 0.0))
        with self._cond:
            while True:
                now = self._now()
                wait = self._wait_s(now, tokens)
                if wait == 0.0:
                    break
                if now >= end:
                    raise TransientBackendError("no slot for the request at the LLM endpoint within this step's time "
                                                f"budget ({self.active} in flight, {self.window} allowed now)")
                self._cond.wait(min(end - now, wait if wait is not None else end - now, 1.0))
            self.active += 1
            self.peak = max(self.peak, self.active)
            self.sent.append((now, tokens))
            return Slot(self.round, self.pause_round, tokens)

    def release(self, slot: Slot, *, rate_limited: bool = False, retry_after_s: float | None = None) -> None:
        """The request of ``slot`` came back: answered or failed (``rate_limited``: an HTTP 429, with its wait)."""
        with self._cond:
            self.active = max(0, self.active - 1)
            if rate_limited:
                self.rate_limited += 1
                self.run = 0
                if slot.round == self.round:  # the first 429 of this round: halve
                    probing = self.window > self.ceiling  # a window above the one known fine was refused
                    self.probe_rounds = min(64, 2 * self.probe_rounds) if probing else 1
                    self.ceiling = max(1, self.window - 1)
                    before, self.window = self.window, max(1, self.window // 2)
                    self.round += 1
                    self.halvings += 1
                    log.info("%s: rate limited (HTTP 429): %d requests in flight at most, was %d", printable(self.name),
                             self.window, before)
                if retry_after_s is not None and slot.pause_round == self.pause_round:
                    wait = max(0.0, min(float(retry_after_s), MAX_RETRY_AFTER_S))
                    self.paused_until = max(self.paused_until, self._now() + wait)
                    self.pause_round += 1
            else:
                self.run += 1
                grow_after = 1 if self.window < self.ceiling else self.window * self.probe_rounds
                if self.run >= grow_after and self.window < self.rates.llm_concurrency:
                    if self.window > self.ceiling:  # the last probe held a whole run: that window is fine too
                        self.ceiling, self.probe_rounds = self.window, 1
                    self.window += 1
                    self.run = 0
            self._cond.notify_all()


_LIMITERS: dict[str, EndpointLimiter] = {}
_RATES: RateOptions = DEFAULT_RATES
_LOCK = threading.Lock()


def install_rates(rates: RateOptions) -> None:
    """This process's rate options (``experiment run``'s flags), for every endpoint, those in use included."""
    global _RATES
    with _LOCK:
        _RATES = rates
        for limiter in _LIMITERS.values():
            limiter.configure(rates)


def limiter_for(endpoint: str) -> EndpointLimiter:
    with _LOCK:
        found = _LIMITERS.get(endpoint)
        if found is None:
            found = _LIMITERS[endpoint] = EndpointLimiter(_RATES, name=endpoint)
        return found


class RateLimitedBackend(Wrapper):
    """Sends each request within its endpoint's limits (:func:`limiter_for`)."""

    def __init__(self, inner: LLMBackend, endpoint: str):
        super().__init__(inner)
        self.endpoint = endpoint

    def generate(self, request: LLMRequest) -> LLMResponse:
        return self._limited([request], lambda: [self.inner.generate(request)])[0]

    def generate_many(self, requests: list[LLMRequest]) -> list[LLMResponse]:
        from .sampling import generate_many

        return self._limited(requests, lambda: generate_many(self.inner, requests))

    def _limited(self, requests: Sequence[LLMRequest], call: object) -> list[LLMResponse]:
        limiter = limiter_for(self.endpoint)
        tokens = 0
        if limiter.rates.tpm is not None and requests:  # counted only where a limit needs it
            tokens = counter_of(self.inner).count(requests[0].messages) + sum(
                r.settings.max_tokens or self.inner.capabilities.max_tokens for r in requests)
        slot = limiter.acquire(tokens)
        try:
            responses: list[LLMResponse] = call()  # type: ignore[operator]
        except TransientBackendError as exc:
            limiter.release(slot, rate_limited=exc.rate_limited, retry_after_s=exc.retry_after_s)
            raise
        except BaseException:
            limiter.release(slot)
            raise
        limiter.release(slot)
        return responses
