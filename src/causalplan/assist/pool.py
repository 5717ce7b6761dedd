"""The sessions a web app serves, and the planner's work on them in the background.

Each session has a lock (steps run in worker threads, one at a time per session) and at most one
**planning job**: asking the planner for the next step (an LLM call, a search) runs in its own
thread, so a request never waits for it — the page shows a working state that polls
:meth:`SessionPool.job` until the step is ready. A reload or a second click while a job runs finds
that job; a finished job's error is shown once, then a reload tries again.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TypeVar

from causalplan.assist.session import AssistSession
from causalplan.assist.store import AssistStore, SessionChanged
from causalplan.errors import CausalplanError

T = TypeVar("T")


@dataclass
class Job:
    """Planning one session's next step."""

    what: str
    started: float = field(default_factory=time.monotonic)
    done: threading.Event = field(default_factory=threading.Event)
    error: CausalplanError | None = None

    @property
    def elapsed(self) -> float:
        return time.monotonic() - self.started


class SessionPool:
    """The sessions being served: loaded on first use, one lock each, one planning job each."""

    def __init__(self, store: AssistStore):
        self.store = store
        self._sessions: dict[int, AssistSession] = {}
        self._locks: dict[int, threading.Lock] = {}
        self._jobs: dict[int, Job] = {}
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

    def plan(self, session_id: int, what: str) -> Job:
        """Start planning the session's next step in a thread (or return the job already running)."""
        with self._guard:
            job = self._jobs.get(session_id)
            if job is not None and not job.done.is_set():
                return job
            job = self._jobs[session_id] = Job(what)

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
