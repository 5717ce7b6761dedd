"""The runner's source of episodes on a shared store: each episode claimed (leased) before an executor
gets it, heartbeats while it plays, the lease released when it is stored or the run ends
(:class:`LeaseSource`; :class:`~causalplan.experiments.chains.ChainLeaseSource` for evolving chains)."""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager, nullcontext
from typing import Any

from causalplan.experiments.executors import deferred_signals
from causalplan.experiments.grid import EpisodeSpec
from causalplan.experiments.store import LeaseOwner, ReadOnlyStoreError, Store, StoreFullError, StoreUnavailableError
from causalplan.experiments.store.failures import record_failure

log = logging.getLogger("causalplan.experiments")


@contextmanager
def one_attempt() -> Iterator[None]:
    """Around one attempt of a store write: SIGINT and SIGTERM wait for it to end (:func:`deferred_signals`),
    and one that arrived is delivered then even when the attempt failed — the store would otherwise try
    again and the signal would be lost while it waits for a database that is away."""
    error: BaseException | None = None
    with deferred_signals():
        try:
            yield
        except BaseException as exc:  # held until the signals are delivered: a KeyboardInterrupt wins
            error = exc
    if error is not None:
        raise error


class _Committed(Exception):
    """A store write that committed and then raised (``error``, held back during it): ``count`` episodes are stored."""

    def __init__(self, count: int, error: BaseException):
        super().__init__(count)
        self.count = count
        self.error = error


class LeaseSource:
    """The runner's episodes for an executor: each claimed on the store before it is handed out.

    ``take(n, quota)`` claims up to ``n`` episodes in grid order in one transaction, at most
    ``quota(label)`` of each planner label (the executor asks for as many as fill its free slots
    with a chunk each, so fast planners claim in large batches and slow ones a few). Episodes
    another live run holds are set aside and looked at again, at most every ``POLL_S``, once
    nothing else is left: they are stored by that run (counted in ``by_others``), or its lease
    goes stale and this run claims them.
    """

    HEARTBEAT_S = 5.0
    POLL_S = 1.0
    #: Seconds :meth:`close` waits for a store write of the background thread before it gives up on the last results
    CLOSE_WAIT_S = 5.0
    #: Finished records that are stored at once, in the caller's thread, whatever the time since the last flush
    FLUSH_AT = 32
    #: Finished records a batch holds before the background thread stores it once its oldest has waited ``flush_s``;
    #: fewer wait until the oldest has waited :attr:`FLUSH_WAITS` times as long (episodes that finish slowly: a
    #: transaction for several, not for each)
    FLUSH_MIN = 8
    FLUSH_WAITS = 8

    def __init__(self, store: Store, experiment_id: str, specs: Sequence[EpisodeSpec], *, limit: int | None = None,
                 config_hash: str | None = None):
        self.store = store
        self.experiment_id = experiment_id
        #: the experiment's config hash: with it, :meth:`finished` stores the records (see there)
        self.config_hash = config_hash
        self.flush_s = store.options.flush_s
        self._results: list[tuple[EpisodeSpec, dict[str, Any]]] = []  # finished, not yet stored (oldest first)
        self._since: float | None = None  # when the oldest of _results finished (time.monotonic)
        self._done: list[tuple[EpisodeSpec, dict[str, Any]]] = []  # stored since the last call of stored()
        self._results_lock = threading.Lock()
        self._writing = threading.Lock()  # one store write of results at a time
        self._write_error: BaseException | None = None  # what stopped the background writes (raised in the caller)
        self.owner = LeaseOwner()
        #: a lease whose heartbeat is older than this (the database's clock) is another run's no more
        self.stale_after_s = store.options.lease_stale_s
        self._beat_s = min(self.HEARTBEAT_S, self.stale_after_s / 4)
        store.drop_dead_leases(experiment_id, self.owner)  # a dead run's leases on this host: taken over at once
        self._specs = {s.key: s for s in specs}
        self._todo = [s.key for s in specs]  # not yet examined, in grid order
        self._busy: list[str] = []  # held by another live run when last examined
        self._stored: list[str] = []  # stored since the last claim: their leases go with the next one
        self._left = limit  # episodes this run may still claim (None: no limit)
        self._last_busy_check = 0.0
        self.by_others = 0
        self.lost_episodes: list[tuple[EpisodeSpec, str]] = []  # handed out, not played (SpecSource.lost)
        self._stop = threading.Event()
        self._beat = threading.Thread(target=self._background, name="causalplan-lease-heartbeat", daemon=True)
        self._beat.start()

    @property
    def exhausted(self) -> bool:
        return self._left == 0 or (not self._todo and not self._busy)

    def take(self, n: int, quota: Callable[[str], int] | None = None) -> list[EpisodeSpec]:
        self._raise_write_error()
        if self.exhausted or n <= 0:
            return []
        n = n if self._left is None else min(n, self._left)
        if self._todo:
            keys, from_todo = self._todo, True
        elif time.monotonic() - self._last_busy_check >= self.POLL_S:
            keys, from_todo = self._busy, False
            self._last_busy_check = time.monotonic()
        else:
            return []
        claim = self.store.claim(
            self.experiment_id, keys, self.owner, n=n, stale_after_s=self.stale_after_s, release=self._stored,
            quota=None if quota is None else (lambda key: self._specs[key].planner_label, quota),
        )
        self._stored = []
        examined = set(claim.claimed) | set(claim.stored) | set(claim.busy)
        if from_todo:
            # busy ones wait for the end; keys of a label at its quota stay (in order) for the next claims
            self._todo = [k for k in self._todo if k not in examined] if examined else self._todo
            self._busy.extend(claim.busy)
        else:
            self._busy = claim.busy + [k for k in self._busy if k not in examined]
        self.by_others += len(claim.stored)
        if self._left is not None:
            self._left -= len(claim.claimed)
        return [self._specs[k] for k in claim.claimed]

    @property
    def shared(self) -> bool:
        """Another live run plays this grid too: it held episodes when they were last examined, or stored some."""
        return bool(self._busy) or self.by_others > 0

    def wait(self) -> None:
        self._stop.wait(self.POLL_S)

    def stop(self) -> None:
        """Claim nothing more (the budget is spent): the episodes already handed out finish, those not claimed
        stay for a rerun."""
        self._left = 0

    def finished(self, spec: EpisodeSpec, record: dict[str, Any] | None = None) -> None:
        """``spec`` finished and its row is ``record``. With the experiment's ``config_hash`` the record is stored,
        its lease released in the same transaction: at once when the store's ``flush_s`` is 0, else together with
        the others that finished meanwhile, by the background thread (:meth:`_flush_due`), or at once, with them,
        when :attr:`FLUSH_AT` are waiting. Without it (the
        caller stored the episode) its lease is released with the next claim (or at :meth:`close`). A store write
        of the background thread that failed past the store's retry budget is raised here."""
        self._raise_write_error()
        if record is None or self.config_hash is None:
            self._stored.append(spec.key)
            return
        with self._results_lock:
            if not self._results:
                self._since = time.monotonic()
            self._results.append((spec, record))
            full = len(self._results) >= self.FLUSH_AT
        if self.flush_s == 0 or full:
            self.flush(guard=one_attempt)

    def flush(self, *, guard: Callable[[], Any] | None = None, retry: bool = True, beat: bool = False) -> int:
        """Store the finished records not yet stored, in one transaction that releases their leases (and, with
        ``beat``, refreshes the heartbeat of the others); returns how many. On a failure they stay, to be stored
        by the next flush."""
        with self._writing:
            return self._flush(guard=guard, retry=retry, beat=beat)

    def _flush_due(self, now: float) -> bool:
        """Whether the background thread stores the waiting records now: the oldest has waited ``flush_s`` and
        :attr:`FLUSH_MIN` are waiting, or it has waited :attr:`FLUSH_WAITS` × ``flush_s``."""
        with self._results_lock:
            if self._since is None or not self._results:
                return False
            waited = now - self._since
            return waited >= self.flush_s and (len(self._results) >= self.FLUSH_MIN
                                               or waited >= self.FLUSH_WAITS * self.flush_s)

    def _flush(self, *, guard: Callable[[], Any] | None, retry: bool, beat: bool = False) -> int:
        with self._results_lock:
            batch, self._results = self._results, []
            since, self._since = self._since, None
        if not batch:
            return 0
        assert self.config_hash is not None
        stored = 0
        try:
            try:
                stored = self._add(batch, guard, retry, beat)
            except StoreFullError:
                if len(batch) == 1:
                    raise
                for item in batch:  # as many as fit, in order, each in its own transaction
                    stored += self._add([item], guard, retry)
                raise
        except _Committed as done:  # an interrupt held back during a write that committed: the batch is stored
            stored += done.count
            self._put_back(batch, stored, since)
            raise done.error from None
        except BaseException:
            self._put_back(batch, stored, since)
            raise
        with self._results_lock:
            self._done.extend(batch)
        return stored

    def _put_back(self, batch: list[tuple[EpisodeSpec, dict[str, Any]]], stored: int, since: float | None) -> None:
        """After a write that failed: the first ``stored`` of ``batch`` are stored, the others wait again (first)."""
        with self._results_lock:
            if stored < len(batch):
                self._since = since if self._since is None or since is None else min(since, self._since)
            self._results[:0] = batch[stored:]
            self._done.extend(batch[:stored])

    def _add(self, batch: list[tuple[EpisodeSpec, dict[str, Any]]], guard: Callable[[], Any] | None, retry: bool,
             beat: bool = False) -> int:
        """Store ``batch`` in one transaction; returns its size. An error the guard raises after the attempt committed
        (a signal held back during it: :func:`one_attempt`) comes as :class:`_Committed`, so that the batch is not
        stored a second time."""
        assert self.config_hash is not None
        committed: list[bool] = []

        @contextmanager
        def noting() -> Iterator[None]:
            with guard() if guard is not None else nullcontext():
                yield
                committed.append(True)  # reached when the attempt returned: before the guard raises what it held

        try:
            self.store.add_episodes(self.experiment_id, self.config_hash, [record for _, record in batch], guard=noting,
                                    release=self.owner.id, beat=beat, retry=retry)
        except BaseException as exc:
            if committed:
                raise _Committed(len(batch), exc) from None
            raise
        return len(batch)

    def stored(self) -> list[tuple[EpisodeSpec, dict[str, Any]]]:
        """The episodes given to :meth:`finished` that have been stored since the last call, oldest first."""
        with self._results_lock:
            done, self._done = self._done, []
        return done

    def _raise_write_error(self) -> None:
        if self._write_error is not None:
            error, self._write_error = self._write_error, None
            raise error

    def lost(self, spec: EpisodeSpec, reason: str) -> None:
        """``spec`` could not be played: noted for the summary, and its lease given up now (another run may
        play it; a rerun does)."""
        self.lost_episodes.append((spec, reason))
        log.info("episode %s failed: %s", spec.key, reason)  # the run reports it at the end
        try:  # noted in the store for `causalplan status` (not a result: the episode stays to be played)
            record_failure(self.store, self.experiment_id, spec.key, reason, host=self.owner.host, pid=self.owner.pid)
            self.store.release(self.experiment_id, self.owner, [spec.key])
        except Exception as exc:  # the lease goes with close(), or goes stale
            log.warning("could not note the failure of %s: %s: %s", spec.key, type(exc).__name__, exc)

    def _background(self) -> None:
        """The run's heartbeat (every lease it holds, in one statement, every ``_beat_s``: in the transaction of a
        store write when one is due, else on its own) and the store writes of the records that finished
        (:meth:`flush`, when :meth:`_flush_due`)."""
        step = self._beat_s if not self.flush_s else min(self._beat_s, self.flush_s / 2)
        last_beat = time.monotonic()
        while not self._stop.wait(step):
            since_beat = time.monotonic() - last_beat
            if self.flush_s and self._write_error is None and self._flush_due(time.monotonic()):
                beat = since_beat >= self._beat_s / 2  # half due: it rides on this write, not in one of its own
                try:
                    # within the store's retry budget: a database away is waited for here
                    if self.flush(beat=beat) and beat:
                        last_beat, since_beat = time.monotonic(), 0.0
                except BaseException as exc:  # past the budget, or not transient: the run stops (raised by the caller)
                    self._write_error = exc
            if since_beat < self._beat_s:
                continue
            last_beat = time.monotonic()
            try:
                self.store.heartbeat(self.owner, retry=False)  # one attempt: the next beat is the retry
            except StoreUnavailableError:  # the database is away: the run waits for it (or stops) in its own thread
                continue
            except Exception as exc:  # never die
                log.warning("lease heartbeat failed: %s: %s", type(exc).__name__, exc)

    def _store_last(self) -> None:
        """What :meth:`close` does first: the records not yet stored are stored (one attempt; a run that stopped
        normally flushed them already, with retries)."""
        if not self._writing.acquire(timeout=self.CLOSE_WAIT_S):  # the background write waits for the database
            log.warning("could not store the last finished episodes of %s: the store is busy", self.experiment_id)
            return
        try:
            self._flush(guard=one_attempt, retry=False)
        except Exception as exc:  # a rerun plays them
            with self._results_lock:
                lost = len(self._results)
            # a store that is away or full: the run's own error says so, in one line
            say = log.info if isinstance(exc, (StoreUnavailableError, ReadOnlyStoreError)) else log.warning
            say("could not store the last %d finished episodes of %s: %s: %s", lost, self.experiment_id,
                type(exc).__name__, exc)
        finally:
            self._writing.release()

    def close(self) -> None:
        """Store the finished records not yet stored, stop the heartbeat, give up every lease this run holds
        (stored or not) and drop those a dead run left on stored episodes. One attempt each (a run stopping does
        not wait for a database that is away: its leases then go stale)."""
        self._stop.set()
        self._beat.join(timeout=5)
        self._store_last()
        try:
            try:
                self.store.release(self.experiment_id, self.owner, retry=False)
            except StoreUnavailableError:  # "database is locked": a connection an interrupt left mid-transaction?
                self.store.engine.dispose()  # closes the pooled connections (rolling back), then once more
                self.store.release(self.experiment_id, self.owner, retry=False)
            self.store.prune_leases(self.experiment_id, retry=False)
        except (ReadOnlyStoreError, StoreUnavailableError):
            pass  # a store that cannot be written holds no lease of this run; one that is away: they go stale
        except Exception as exc:  # do not hide why the run stopped; the leases go stale
            log.warning("could not release the leases of %s: %s: %s", self.owner.id, type(exc).__name__, exc)
