"""The runner's source of episodes on a shared store: each episode claimed (leased) before an executor
gets it, heartbeats while it plays, the lease released when it is stored or the run ends
(:class:`LeaseSource`; :class:`~causalplan.experiments.chains.ChainLeaseSource` for evolving chains)."""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from typing import Any

from causalplan.experiments.executors import deferred_signals
from causalplan.experiments.grid import EpisodeSpec
from causalplan.experiments.store import LeaseOwner, ReadOnlyStoreError, Store, StoreUnavailableError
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

    def __init__(self, store: Store, experiment_id: str, specs: Sequence[EpisodeSpec], *, limit: int | None = None):
        self.store = store
        self.experiment_id = experiment_id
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
        self._beat = threading.Thread(target=self._heartbeat, name="causalplan-lease-heartbeat", daemon=True)
        self._beat.start()

    @property
    def exhausted(self) -> bool:
        return self._left == 0 or (not self._todo and not self._busy)

    def take(self, n: int, quota: Callable[[str], int] | None = None) -> list[EpisodeSpec]:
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

    def wait(self) -> None:
        self._stop.wait(self.POLL_S)

    def stop(self) -> None:
        """Claim nothing more (the budget is spent): the episodes already handed out finish, those not claimed
        stay for a rerun."""
        self._left = 0

    def finished(self, spec: EpisodeSpec, record: dict[str, Any] | None = None) -> None:
        """``spec`` is stored (its row is ``record``): its lease is released with the next claim (or at :meth:`close`)."""
        self._stored.append(spec.key)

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

    def _heartbeat(self) -> None:
        while not self._stop.wait(self._beat_s):
            try:
                self.store.heartbeat(self.owner, retry=False)  # one attempt: the next beat is the retry
            except StoreUnavailableError:  # the database is away: the run waits for it (or stops) in its own thread
                continue
            except Exception as exc:  # never die
                log.warning("lease heartbeat failed: %s: %s", type(exc).__name__, exc)

    def close(self) -> None:
        """Stop the heartbeat, give up every lease this run holds (stored or not) and drop those
        a dead run left on stored episodes. One attempt each (a run stopping does not wait for a
        database that is away: its leases then go stale)."""
        self._stop.set()
        self._beat.join(timeout=5)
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
