"""Transient database faults waited out: a store operation retried, whole, on a fresh connection.

A store operation is one transaction (or one read). When the database fails it for a reason that
passes — a lost connection, a server restarting or shutting down (PostgreSQL's ``AdminShutdown``,
SQLSTATE 57P01), starting up, out of connection slots, a serialization failure or deadlock, a lock
timeout, SQLite's "database is locked" — the operation is run again from its start on a fresh
connection (the engine pre-pings pooled connections, and the pool is emptied after a failure), with
backoff, until it succeeds or the budget (:attr:`StoreOptions.retry_s`, 300 s by default) is spent.
Then :class:`StoreUnavailableError`: one line naming the store, its password masked. A wait is said once, on
the ``causalplan.experiments`` logger at WARNING (shown on stderr): that the run is waiting, for what and
until when it waits, and once the store answers again, that it is back and after how long.

A full disk (SQLite's "database or disk is full", PostgreSQL's SQLSTATE 53100) is not waited for:
:class:`StoreFullError`, one line naming the store and saying what is kept — everything stored before, the
store consistent (each episode is one transaction, and the one that failed is rolled back).

Retrying is safe because each operation is idempotent as a whole: an episode already stored is
skipped, a lease this run holds is renewed, a migration or registration re-checks what is there.
So a commit whose acknowledgement was lost with the connection changes nothing when it is repeated,
and nothing is ever half-written: an episode is one transaction.

What does not pass is not waited for: a wrong password, a database that does not exist, a server
never reached since the store was opened (a mistyped address is said at once), bad SQL.
"""

from __future__ import annotations

import contextlib
import logging
import re
import threading
import time
from collections.abc import Callable
from contextlib import AbstractContextManager
from datetime import datetime
from typing import Any, TypeVar

from pydantic import Field
from sqlalchemy.exc import DBAPIError

from causalplan.errors import CausalplanError, one_line
from causalplan.options import OPERATIONAL, Options
from causalplan.redact import redact

log = logging.getLogger("causalplan.experiments")

T = TypeVar("T")

#: The default budget (seconds) a store operation waits out transient database faults.
DEFAULT_RETRY_S = 300.0
#: The default time (seconds) after its last heartbeat that a lease is stale.
DEFAULT_LEASE_STALE_S = 60.0
#: The default time (seconds) a run gathers finished episodes before it stores them together.
DEFAULT_FLUSH_S = 0.5


class StoreOptions(Options):
    """How a run uses its results store. All are operational: not part of any config or its hash,
    so a run stopped by its budget resumes on the same store with another."""

    retry_s: float = Field(
        default=DEFAULT_RETRY_S, ge=0, le=7 * 86400,
        description="Seconds a store operation waits out transient database faults (lost connection, server "
        "restart, lock timeout, serialization failure) before the run stops; 0: not at all.",
        json_schema_extra={OPERATIONAL: True},
    )
    lease_stale_s: float = Field(
        default=DEFAULT_LEASE_STALE_S, gt=0, le=7 * 86400,
        description="Seconds after its last heartbeat, on the database's clock, that another run's lease is "
        "taken over (a lease of a dead process on this host is taken over at once).",
        json_schema_extra={OPERATIONAL: True},
    )
    flush_s: float = Field(
        default=DEFAULT_FLUSH_S, ge=0, le=60,
        description="Seconds a run gathers its finished episodes before it stores them, in one transaction that also "
        "releases their leases (fewer than 8 wait up to 8 × SECONDS for others); 0: each as it finishes. A run "
        "killed with SIGKILL loses those not stored yet besides those in flight (a rerun plays them).",
        json_schema_extra={OPERATIONAL: True},
    )


class StoreUnavailableError(CausalplanError):
    """The results store could not be reached within the retry budget (nothing stored is lost)."""


class StoreFullError(StoreUnavailableError):
    """The results store's disk (or database) is full: nothing more can be written; what is stored is kept."""


#: SQLAlchemy's pointer to its web pages, which it appends to each message: not for a one-line error.
_BACKGROUND = re.compile(r"\s*\(Background on this error at: [^)]*\)")


def db_error_text(exc: BaseException, limit: int = 200) -> str:
    """What the database said, on one line: the driver's own message where there is one (not SQLAlchemy's
    statement and parameters, nor its "Background on this error at: …" link), secrets masked, cut at ``limit``."""
    orig = getattr(exc, "orig", None)
    text = _BACKGROUND.sub("", one_line(orig if orig is not None else exc))
    return redact(text)[:limit]


#: SQLite's result code of a full disk or database (SQLITE_FULL).
_SQLITE_FULL = 13


def disk_full(exc: BaseException) -> bool:
    """Whether ``exc`` says the store's disk (or database) is full: SQLite's SQLITE_FULL ("database or disk is
    full"), PostgreSQL's SQLSTATE 53100, or the system's "No space left on device"."""
    orig = getattr(exc, "orig", None)
    if orig is None:
        return False
    state = getattr(orig, "sqlstate", None) or getattr(orig, "pgcode", None)
    if state == "53100" or getattr(orig, "sqlite_errorcode", None) == _SQLITE_FULL:
        return True
    text = str(orig).lower()
    return "database or disk is full" in text or "no space left on device" in text


#: SQLSTATEs that pass: the server restarting or busy, a transaction that lost a race.
TRANSIENT_SQLSTATES = {
    "40001": "serialization failure",
    "40P01": "deadlock",
    "55P03": "lock timeout",
    "57P01": "the server is shutting down",
    "57P02": "the server crashed",
    "57P03": "the server is starting up",
    "53300": "too many connections",
    "53400": "configuration limit exceeded",
}
#: Words of a connection failure that waiting does not mend (the server answered and said no).
_PERMANENT = (
    "password", "authentication", "does not exist", "pg_hba.conf", "permission denied", "no such database",
    "invalid", "unsupported", "certificate", "ssl",
)
#: Words of a server on its way down or up: waited for even before the store first connected.
_STARTING_OR_STOPPING = ("starting up", "shutting down", "in recovery mode", "not yet accepting connections")


def transient(exc: BaseException, *, connected: bool) -> str | None:
    """Why ``exc`` is a database fault worth waiting out (a few words), or None.

    ``connected``: whether this store has reached its database before; until it has, a server that
    cannot be reached is an error at once (a wrong address), unless it says it is starting up."""
    if not isinstance(exc, DBAPIError):
        return None
    orig = exc.orig
    state = getattr(orig, "sqlstate", None) or getattr(orig, "pgcode", None)
    text = str(orig).lower()
    if state in TRANSIENT_SQLSTATES:
        return TRANSIENT_SQLSTATES[state]
    if isinstance(state, str) and state.startswith("08") and connected:  # connection exception
        return "connection lost"
    if "database is locked" in text or "database table is locked" in text:  # SQLite, past its busy timeout
        return "database is locked"
    if type(orig).__module__.startswith("sqlite3"):  # a file: nothing else about it passes by waiting
        return None
    if any(w in text for w in _STARTING_OR_STOPPING):
        return "the server is starting up or shutting down"
    if state is not None or any(w in text for w in _PERMANENT):
        return None
    if exc.connection_invalidated:
        return "connection lost"
    if connected and exc.__class__.__name__ in ("OperationalError", "InterfaceError"):
        return "cannot reach the server"
    return None


class Retrier:
    """Runs store operations within the retry budget (see the module docstring).

    ``name``: the store as messages show it (password masked); ``reset``: empties the connection
    pool after a failure (the next attempt connects afresh)."""

    MAX_DELAY_S = 2.0

    def __init__(self, name: str, budget_s: float, reset: Callable[[], None]):
        self.name = name
        self.budget_s = budget_s
        self.reset = reset
        self.connected = False  # the database answered once: a connection failure from now on is a fault
        self.down = False  # the budget ran out: later operations try once (a run stopping releases what it can)
        self._waiting_since: float | None = None  # monotonic: when the wait being said began (None: none)
        self._said = threading.Lock()  # the heartbeat's thread and the run's share a store

    def _waiting(self, reason: str) -> None:
        """Say once, for the whole outage, that the run waits: for what and until when (this operation's budget)."""
        with self._said:
            if self._waiting_since is not None:
                return
            self._waiting_since = time.monotonic()
        until = datetime.fromtimestamp(time.time() + self.budget_s).strftime("%H:%M:%S")
        log.warning("waiting for the results store %s (%s): trying again until %s, %g s from now, then the run "
                    "stops", self.name, reason, until, self.budget_s)

    def _back(self) -> None:
        with self._said:
            since, self._waiting_since = self._waiting_since, None
        if since is not None:
            log.warning("the results store %s is back after %.1f s", self.name, time.monotonic() - since)

    def __call__(
        self, op: Callable[[], T], *, retry: bool = True, guard: Callable[[], AbstractContextManager[Any]] | None = None,
    ) -> T:
        """``op()``, run again on a transient fault until the budget is spent. ``retry=False``: one attempt
        (a transient fault is then :class:`StoreUnavailableError` at once). ``guard``: a context each attempt
        runs in (the runner's deferral of signals: a Ctrl-C waits for a transaction, not for the budget)."""
        started: float | None = None
        delay = 0.05
        while True:
            try:
                with guard() if guard is not None else contextlib.nullcontext():
                    result = op()
            except DBAPIError as exc:
                if disk_full(exc):
                    raise StoreFullError(
                        f"the results store {self.name} is full ({db_error_text(exc)}): nothing more can be written; "
                        "everything stored before is kept and the store is consistent: free space on its disk, then "
                        "rerun the same command to resume"
                    ) from None
                reason = transient(exc, connected=self.connected)
                if reason is None:
                    raise
                with contextlib.suppress(Exception):
                    self.reset()
                now = time.monotonic()
                if started is None:
                    started = now
                    if retry and not self.down and self.budget_s > 0:
                        self._waiting(reason)
                waited = now - started
                if not retry or self.down or waited >= self.budget_s:
                    if retry and not self.down:
                        self.down = True
                    raise StoreUnavailableError(self._message(reason, exc, waited if retry else 0.0)) from None
                time.sleep(min(delay, max(0.0, self.budget_s - waited)))
                delay = min(2 * delay, self.MAX_DELAY_S)
                continue
            self.connected = True
            self.down = False
            if retry:  # a lone attempt (a heartbeat) that got through proves little: the run's own work says it
                self._back()
            return result

    def _message(self, reason: str, exc: DBAPIError, waited: float) -> str:
        detail = db_error_text(exc)
        waited_text = f" for {waited:.0f} s" if waited > 0 else ""
        return (f"the results store {self.name} cannot be reached{waited_text} ({reason}: {detail}); nothing stored "
                "is lost: rerun the same command to resume once the database is back")
