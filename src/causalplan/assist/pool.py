"""The sessions a web app serves, and the planner's work on them in the background.

Each session has a lock (steps run in worker threads, one at a time per session) and at most one
**planning job**: asking the planner for the next step (an LLM call, a search) runs in its own
thread, so a request never waits for it — the page shows a working state that polls
:meth:`SessionPool.job` until the step is ready. A reload or a second click while a job runs finds
that job; a finished job's error is shown once, then a reload tries again.

Starting a session is a **start job** too (:meth:`SessionPool.start`): building the planner, and
for ``llm:SPEC`` eliciting the causal model from an LLM, runs in a thread, keyed by the start form's
token, so the form's POST answers at once and a second click (or a reload of the start's working
page) finds the same job instead of starting a second session. When the session is stored, its
first step is planned at once (a planning job). A start that failed keeps its error, so its page
shows the same one-line message on a reload rather than starting again.
"""

from __future__ import annotations

import threading
import time
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TypeVar

from causalplan.assist.session import AssistSession
from causalplan.assist.store import AssistStore, SessionChanged
from causalplan.errors import CausalplanError

T = TypeVar("T")


@dataclass
class Job:
    """Planning one session's next step; ``answered``: what the working page keeps on screen meanwhile
    (the step just answered and the answer: :func:`causalplan.assist.views.answered_lines`)."""

    what: str
    answered: tuple[str, ...] = ()
    started: float = field(default_factory=time.monotonic)
    done: threading.Event = field(default_factory=threading.Event)
    error: CausalplanError | None = None

    @property
    def elapsed(self) -> float:
        return time.monotonic() - self.started


@dataclass
class StartJob(Job):
    """Starting a session from the form: ``what`` changes as it goes (:meth:`say`); then the session's id,
    or the error (the form's ``fields`` are kept to show the form again with it)."""

    fields: dict[str, str] = field(default_factory=dict)
    session_id: int | None = None

    def say(self, what: str) -> None:
        self.what = what


#: Start jobs kept (a reload of a start's page finds its session or its error); past this, the oldest
#: finished ones are forgotten.
KEPT_STARTS = 256


class SessionPool:
    """The sessions being served: loaded on first use, one lock each, one planning job each."""

    def __init__(self, store: AssistStore):
        self.store = store
        self._sessions: dict[int, AssistSession] = {}
        self._locks: dict[int, threading.Lock] = {}
        self._jobs: dict[int, Job] = {}
        self._starts: OrderedDict[str, StartJob] = OrderedDict()
        self._guard = threading.Lock()

    def _lock(self, session_id: int) -> threading.Lock:
        with self._guard:
            return self._locks.setdefault(session_id, threading.Lock())

    def run(self, session_id: int, fn: Callable[[AssistSession], T]) -> T:
        """``fn(session)`` under the session's lock, the session brought up to date with the store first."""
        if session_id not in self._sessions and self.store.revision(session_id) is None:
            self.store.session(session_id)  # AssistError "no session": no lock kept for an unknown id
        with self._lock(session_id):
            session = self._sessions.get(session_id)
            if session is None:
                session = AssistSession(self.store, session_id)
                self._sessions[session_id] = session
            else:
                session.refresh()
            return fn(session)

    def add(self, session: AssistSession) -> None:
        with self._lock(session.id):
            self._sessions[session.id] = session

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
        """Start planning the session's next step if it needs one (None: it does not, e.g. finished)."""
        needs, number = self.run(session_id, lambda s: (s.needs_planning, s.step_number))
        return self.plan(session_id, f"Planning step {number}", answered) if needs else None

    def plan(self, session_id: int, what: str, answered: tuple[str, ...] = ()) -> Job:
        """Start planning the session's next step in a thread (or return the job already running)."""
        with self._guard:
            job = self._jobs.get(session_id)
            if job is not None and not job.done.is_set():
                return job
            job = self._jobs[session_id] = Job(what, answered)

        def work() -> None:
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

        threading.Thread(target=work, name=f"causalplan-plan-{session_id}", daemon=True).start()
        return job

    # ----- starting a session in the background -------------------------------------------
    def start_job(self, token: str) -> StartJob | None:
        """The start job of the form with ``token`` (running or finished), if there is one."""
        with self._guard:
            return self._starts.get(token)

    def start(self, token: str, what: str, fields: dict[str, str],
              make: Callable[[Callable[[str], None]], AssistSession]) -> StartJob:
        """Start a session in a thread, ``make(say)`` creating it (``say`` tells what it does now), then
        plan its first step; or return the job already started with this form ``token`` (a double click)."""
        with self._guard:
            job = self._starts.get(token)
            if job is not None:
                return job
            job = self._starts[token] = StartJob(what, fields=dict(fields))
            finished = [t for t, j in self._starts.items() if j.done.is_set()]
            for old in finished[: max(0, len(self._starts) - KEPT_STARTS)]:
                del self._starts[old]

        def work() -> None:
            try:
                session = make(job.say)
                self.add(session)
                job.session_id = session.id
            except CausalplanError as exc:  # a bad causal model, a failing LLM, a read-only store
                job.error = exc
            except Exception as exc:
                job.error = CausalplanError(f"starting the session failed: {type(exc).__name__}: {exc}")
            finally:
                job.done.set()
            if job.session_id is None:
                return
            try:  # the first step at once (else the session's page starts it, and shows what fails)
                self.plan_next(job.session_id)
            except CausalplanError:
                pass

        threading.Thread(target=work, name=f"causalplan-start-{token[:8]}", daemon=True).start()
        return job
