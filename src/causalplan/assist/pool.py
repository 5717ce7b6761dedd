"""The sessions a web app serves, and the planner's work on them in the background.

Each session has a lock (steps run in worker threads, one at a time per session) and at most one
**planning job**: asking the planner for the next step (an LLM call, a search) runs in the background,
so a request never waits for it — the page shows a working state that polls
:meth:`SessionPool.job` until the step is ready. A reload or a second click while a job runs finds
that job; a finished job's error is shown once, then a reload tries again.

Starting a session is a **start job** too (:meth:`SessionPool.start`): building the planner, and
for ``llm:SPEC`` eliciting the causal model from an LLM, runs in the background, keyed by the start
form's token, so the form's POST answers at once and a second click (or a reload of the start's working
page) finds the same job instead of starting a second session. When the session is stored, its
first step is planned at once (a planning job). A start that failed keeps its error, so its page
shows the same one-line message on a reload rather than starting again.

The work is **bounded** (:class:`~causalplan.assist.serving.ServeLimits`): jobs run on a fixed number
of threads (:class:`Workers`), a bounded number wait for one, and past that the work is refused with
:class:`Busy` (the page: 503 with ``Retry-After``); a client address has a bounded number of starts
going at once (429). Sessions leave memory when unused for a while or when more are kept than allowed
(least recently used first): their state is the store's, and the next request replays them from it.
"""

from __future__ import annotations

import ctypes
import gc
import threading
import time
from collections import OrderedDict, deque
from collections.abc import Callable, MutableMapping
from dataclasses import dataclass, field
from typing import Any, TypeVar

from causalplan.assist.serving import ServeLimits
from causalplan.assist.session import AssistSession
from causalplan.assist.store import AssistStore, SessionChanged
from causalplan.errors import CausalplanError

T = TypeVar("T")
K = TypeVar("K")

#: What a job's working page says while it waits for a free thread.
WAITING = "Waiting for the planner: the server is busy with other sessions"


@dataclass
class Job:
    """Planning one session's next step; ``answered``: what the working page keeps on screen meanwhile
    (the step just answered and the answer: :func:`causalplan.assist.views.answered_lines`)."""

    what: str
    answered: tuple[str, ...] = ()
    started: float = field(default_factory=time.monotonic)
    done: threading.Event = field(default_factory=threading.Event)
    error: CausalplanError | None = None
    #: True until a thread takes the job up (its working page says it waits: :data:`WAITING`).
    queued: bool = True

    @property
    def elapsed(self) -> float:
        return time.monotonic() - self.started

    @property
    def shown(self) -> str:
        """What its working page says it does."""
        return WAITING if self.queued else self.what


@dataclass
class StartJob(Job):
    """Starting a session from the form: ``what`` changes as it goes (:meth:`say`); then the session's id,
    or the error (the form's ``fields`` are kept to show the form again with it). ``client``: the address
    it came from (its starts at once are bounded)."""

    fields: dict[str, str] = field(default_factory=dict)
    session_id: int | None = None
    client: str = ""

    def say(self, what: str) -> None:
        self.what = what


#: Start jobs kept (a reload of a start's page finds its session or its error); past this, the oldest
#: finished ones are forgotten.
KEPT_STARTS = 256
#: Seconds between two :func:`give_back_memory` (a collection of a large heap takes a while).
GIVE_BACK_EVERY_S = 5.0
#: Seconds a worker thread without work waits for more before it ends.
WORKER_IDLE_S = 30.0


def give_back_memory() -> None:
    """Collect the cycles freed objects are in, and hand the heap they freed back to the system. glibc
    keeps freed memory in its arenas for later use: without ``malloc_trim(0)`` the server's resident
    memory stayed at its peak after the sessions left it. Elsewhere (no ``malloc_trim``) only the collection."""
    gc.collect()
    try:
        trim = ctypes.CDLL(None).malloc_trim
    except (OSError, AttributeError):
        return
    trim(0)


class Busy(Exception):
    """Work refused for now: ``status`` 503 (every thread busy and the queue full) or 429 (this client has
    as many starts going as it may); ``retry_after``: the seconds to wait."""

    def __init__(self, message: str, status: int, retry_after: int):
        super().__init__(message)
        self.status = status
        self.retry_after = retry_after


class Workers:
    """At most ``size`` daemon threads running the work submitted, at most ``queue`` more waiting for
    one; :class:`Busy` past that. Threads are made as work comes and end after :data:`WORKER_IDLE_S`
    without any (daemon threads: a job stuck on a slow LLM call does not hold up the server's exit)."""

    def __init__(self, size: int, queue: int, retry_after: int, name: str = "causalplan-work"):
        self.size, self.queue, self.retry_after, self.name = size, queue, retry_after, name
        self._cond = threading.Condition()
        self._waiting: deque[Callable[[], None]] = deque()
        self._threads = 0
        self._busy = 0

    @property
    def pending(self) -> int:
        """Work running or waiting."""
        with self._cond:
            return self._busy + len(self._waiting)

    def submit(self, work: Callable[[], None]) -> None:
        """Run ``work`` (which handles its own errors) on a thread, or :class:`Busy`."""
        with self._cond:
            if self._busy + len(self._waiting) >= self.size + self.queue:
                raise Busy(f"the server is busy: {self.size} planner jobs are running and {len(self._waiting)} "
                           f"are waiting; try again in {self.retry_after} s", 503, self.retry_after)
            self._waiting.append(work)
            if self._threads - self._busy < len(self._waiting) and self._threads < self.size:
                self._threads += 1
                threading.Thread(target=self._work, name=f"{self.name}-{self._threads}", daemon=True).start()
            else:
                self._cond.notify()

    def _work(self) -> None:
        while True:
            with self._cond:
                deadline = time.monotonic() + WORKER_IDLE_S
                while not self._waiting:
                    left = deadline - time.monotonic()
                    if left <= 0:
                        self._threads -= 1
                        return
                    self._cond.wait(left)
                work = self._waiting.popleft()
                self._busy += 1
            try:
                work()
            finally:
                with self._cond:
                    self._busy -= 1


@dataclass
class _Held:
    """A session in memory: its lock, the session once loaded, who is using it and since when it is not."""

    lock: threading.Lock = field(default_factory=threading.Lock)
    session: AssistSession | None = None
    users: int = 0
    used: float = field(default_factory=time.monotonic)


class SessionPool:
    """The sessions being served: loaded on first use, one lock each, one planning job each, the work on
    :class:`Workers`; the sessions unused for ``limits.idle_s`` (or past ``limits.keep_sessions``) leave memory.
    ``clock`` and ``timer`` (False: no timer calls :meth:`sweep`) are for tests."""

    def __init__(self, store: AssistStore, limits: ServeLimits | None = None,
                 clock: Callable[[], float] = time.monotonic, timer: bool = True):
        self.store = store
        self._timer = timer
        self.limits = limits or ServeLimits()
        self.workers = Workers(self.limits.jobs, self.limits.queue, self.limits.retry_after_s,
                               name=f"causalplan-work-{id(self):x}")
        self._clock = clock
        self._held: OrderedDict[int, _Held] = OrderedDict()  # least recently used first
        self._jobs: dict[int, Job] = {}
        self._starts: OrderedDict[str, StartJob] = OrderedDict()
        self._guard = threading.Lock()
        self._sweeper: threading.Timer | None = None
        self._left = 0  # sessions that left memory since it was last given back
        self._given_back = -GIVE_BACK_EVERY_S  # when (the clock) it was

    # ----- the sessions in memory ------------------------------------------------------------
    def _take(self, session_id: int) -> _Held:
        with self._guard:
            held = self._held.get(session_id)
            if held is None:
                held = self._held[session_id] = _Held(used=self._clock())
            held.users += 1
            self._held.move_to_end(session_id)
            return held

    def _give_back(self, held: _Held) -> None:
        with self._guard:
            held.users -= 1
            held.used = self._clock()
            self._evict()
            self._schedule()

    def sweep(self) -> None:
        """Let the idle sessions leave memory now, and give the memory of those that left back to the
        system (:func:`give_back_memory`); a timer calls it while any are held, so that they leave
        without a request to notice them."""
        with self._guard:
            self._sweeper = None
            self._evict()
            left, self._left = self._left, 0
        if left:
            give_back_memory()
        with self._guard:
            if left:
                self._given_back = self._clock()
            self._schedule()

    def _schedule(self) -> None:
        """Under the guard: the timer of :meth:`sweep` (none is set): when the least recently used session
        nobody uses is due to leave, or, sessions having left, soon (at most one :func:`give_back_memory`
        in :data:`GIVE_BACK_EVERY_S`); none while no session is held."""
        if self._sweeper is not None or not (self._held or self._left) or not self._timer:
            return
        now = self._clock()
        unused = [held.used for held in self._held.values() if not held.users]
        delay = min(unused) + self.limits.idle_s - now if unused else self.limits.idle_s
        if self._left:
            delay = min(delay, self._given_back + GIVE_BACK_EVERY_S - now)
        self._sweeper = threading.Timer(max(0.5, delay + 0.1), self.sweep)
        self._sweeper.daemon = True
        self._sweeper.start()

    def _evict(self) -> None:
        """Under the guard: drop the sessions nobody uses that are idle or past the number kept."""
        now = self._clock()
        over = len(self._held) - self.limits.keep_sessions
        for session_id, held in list(self._held.items()):  # least recently used first
            if held.users:
                continue
            if over > 0 or now - held.used >= self.limits.idle_s:
                del self._held[session_id]
                over -= 1
                self._left += 1
                job = self._jobs.get(session_id)
                if job is not None and job.done.is_set() and job.error is None:
                    del self._jobs[session_id]

    def in_memory(self) -> list[int]:
        """The ids of the sessions held in memory (least recently used first)."""
        with self._guard:
            return [i for i, held in self._held.items() if held.session is not None]

    def run(self, session_id: int, fn: Callable[[AssistSession], T]) -> T:
        """``fn(session)`` under the session's lock, the session brought up to date with the store first
        (loaded from it if it is not in memory)."""
        with self._guard:
            known = session_id in self._held
        if not known and self.store.revision(session_id) is None:
            self.store.session(session_id)  # AssistError "no session": nothing kept for an unknown id
        held = self._take(session_id)
        try:
            with held.lock:
                if held.session is None:
                    held.session = AssistSession(self.store, session_id)
                else:
                    held.session.refresh()
                return fn(held.session)
        finally:
            self._give_back(held)

    def add(self, session: AssistSession) -> None:
        held = self._take(session.id)
        try:
            with held.lock:
                held.session = session
        finally:
            self._give_back(held)

    # ----- planning in the background ----------------------------------------------------
    def job(self, session_id: int) -> Job | None:
        """The session's planning job, running or finished and not yet collected."""
        with self._guard:
            return self._jobs.get(session_id)

    def collect(self, session_id: int) -> CausalplanError | None:
        """Forget a finished job; its error, if it failed (shown once)."""
        with self._guard:
            job = self._jobs.get(session_id)
            if job is None or not job.done.is_set():
                return None
            del self._jobs[session_id]
            return job.error

    def plan_next(self, session_id: int, answered: tuple[str, ...] = ()) -> Job | None:
        """Start planning the session's next step if it needs one (None: it does not, e.g. finished);
        :class:`Busy` when the work cannot be taken now."""
        needs, number = self.run(session_id, lambda s: (s.needs_planning, s.step_number))
        return self.plan(session_id, f"Planning step {number}", answered) if needs else None

    def plan(self, session_id: int, what: str, answered: tuple[str, ...] = ()) -> Job:
        """Plan the session's next step in the background (or return the job already running); :class:`Busy`."""
        job, work = self._planning(session_id, what, answered)
        if work is not None:
            self._submit(work, self._jobs, session_id, job)
        return job

    def _submit(self, work: Callable[[], None], jobs: MutableMapping[K, Any], key: K, job: Job) -> None:
        """Hand ``work`` to the workers; refused (:class:`Busy`, raised on), its job ``jobs[key]`` is forgotten."""
        try:
            self.workers.submit(work)
        except Busy:
            with self._guard:
                if jobs.get(key) is job:
                    del jobs[key]
            raise

    def _planning(self, session_id: int, what: str,
                  answered: tuple[str, ...] = ()) -> tuple[Job, Callable[[], None] | None]:
        """The session's planning job, and the work that plans the step (None: a job was running already)."""
        with self._guard:
            job = self._jobs.get(session_id)
            if job is not None and not job.done.is_set():
                return job, None
            job = self._jobs[session_id] = Job(what, answered)

        def work() -> None:
            job.queued = False
            try:
                self.run(session_id, lambda s: s.suggest())
            except SessionChanged:  # written elsewhere meanwhile: the page shows it as it is now
                pass
            except CausalplanError as exc:  # a failing LLM backend, a read-only store, a session changed
                job.error = exc
            except Exception as exc:
                job.error = CausalplanError(f"planning failed: {type(exc).__name__}: {exc}")
            finally:
                job.done.set()

        return job, work

    # ----- starting a session in the background -------------------------------------------
    def start_job(self, token: str) -> StartJob | None:
        """The start job of the form with ``token`` (running or finished), if there is one."""
        with self._guard:
            return self._starts.get(token)

    def start(self, token: str, what: str, fields: dict[str, str],
              make: Callable[[Callable[[str], None]], AssistSession], client: str = "") -> StartJob:
        """Start a session in the background, ``make(say)`` creating it (``say`` tells what it does now),
        then plan its first step; or return the job already started with this form ``token`` (a double
        click). :class:`Busy` when ``client`` has as many starts going as it may, or the work cannot be taken."""
        with self._guard:
            job = self._starts.get(token)
            if job is not None:
                return job
            going = sum(1 for j in self._starts.values() if j.client == client and not j.done.is_set())
            if going >= self.limits.starts_per_client:
                raise Busy(f"{going} sessions of yours are being started; wait until one of them is ready "
                           f"(try again in {self.limits.retry_after_s} s)", 429, self.limits.retry_after_s)
            job = self._starts[token] = StartJob(what, fields=dict(fields), client=client)
            finished = [t for t, j in self._starts.items() if j.done.is_set()]
            for old in finished[: max(0, len(self._starts) - KEPT_STARTS)]:
                del self._starts[old]

        def work() -> None:
            job.queued = False
            first_step: Callable[[], None] | None = None
            try:
                session = make(job.say)
                self.add(session)
                job.session_id = session.id
                try:  # its first step is planned at once, on this thread (the session's page shows that job)
                    needs, number = self.run(session.id, lambda s: (s.needs_planning, s.step_number))
                    if needs:
                        _, first_step = self._planning(session.id, f"Planning step {number}")
                except CausalplanError:  # the session's page plans it, and shows what fails
                    pass
            except CausalplanError as exc:  # a bad causal model, a failing LLM, a read-only store
                job.error = exc
            except Exception as exc:
                job.error = CausalplanError(f"starting the session failed: {type(exc).__name__}: {exc}")
            finally:
                job.done.set()
            if first_step is not None:
                first_step()

        self._submit(work, self._starts, token, job)
        return job
