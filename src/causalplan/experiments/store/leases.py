"""Claims and leases: how several runs (processes or machines) on one store share a grid.

A lease is taken before an episode is played and deleted in the transaction that stores it; one
whose heartbeat is older than the stale time, or whose owner is dead on this host, is stale and may
be claimed again, so no run plays an episode another is playing or has stored.

Lease times (``claimed_at``, ``heartbeat_at``) are the database's clock (:meth:`StoreBase.db_now`),
never a host's: machines whose clocks disagree agree on a lease's age. An owner is dead on this host
when its pid is gone, a zombie, or now another process (its start time, in the owner's id, differs);
a run starting takes over such leases at once (:meth:`LeaseStore.drop_dead_leases`), and those on
episodes already stored, wherever they are in the grid. "This host" is the host identity of
:func:`causalplan.processes.host_id` — host name, machine id, boot id and pid namespace — not the host name
alone: a run on a machine cloned from the same image, or in a container of its own pid namespace with the host's
name, has pids of its own, and its leases go stale by their heartbeats only."""

from __future__ import annotations

import os
import uuid
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

import sqlalchemy as sa
from sqlalchemy.engine import Connection

from causalplan.experiments.store.base import StoreBase
from causalplan.experiments.store.schema import EPISODES, LEASES
from causalplan.processes import host_id, is_gone, same_host, start_ticks


def release_leases(conn: Connection, experiment_id: str, owner: str | None, keys: list[str] | None) -> None:
    """Delete ``owner``'s leases of the experiment (on ``keys``, or all of them) in the transaction of ``conn``."""
    if owner is None:
        return
    q = sa.delete(LEASES).where(LEASES.c.experiment_id == experiment_id, LEASES.c.owner == owner)
    if keys is None:
        conn.execute(q)
        return
    for i in range(0, len(keys), 500):
        conn.execute(q.where(LEASES.c.episode_key.in_(keys[i : i + 500])))


def beat_leases(conn: Connection, owner: str, now: Any) -> int:
    """Refresh the heartbeat of every lease ``owner`` holds to ``now`` (the database's clock, an SQL expression:
    one statement), in the transaction of ``conn``; returns how many it holds."""
    result = conn.execute(sa.update(LEASES).where(LEASES.c.owner == owner).values(heartbeat_at=now))
    return int(result.rowcount or 0)


def _token() -> str:
    """A new owner token: random, and this process's start time (a pid reused later is told apart)."""
    start = start_ticks(os.getpid())
    return uuid.uuid4().hex[:12] + (f".{start}" if start else "")


@dataclass(frozen=True)
class LeaseOwner:
    """Who holds a lease: this process (``token`` tells two runs of one process apart, and holds the
    process's start time where the system tells it)."""

    host: str = field(default_factory=host_id)
    pid: int = field(default_factory=os.getpid)
    token: str = field(default_factory=_token)

    @property
    def id(self) -> str:
        return f"{self.host}:{self.pid}:{self.token}"


@dataclass
class Claim:
    """What one claim found: the keys now leased to us, those stored already, those another live run holds."""

    claimed: list[str] = field(default_factory=list)
    stored: list[str] = field(default_factory=list)
    busy: list[str] = field(default_factory=list)


class LeaseStore(StoreBase):
    """The store's lease protocol (table ``episode_leases``)."""

    def claim(
        self, experiment_id: str, keys: Sequence[str], owner: LeaseOwner, *, n: int, stale_after_s: float | None = None,
        release: Sequence[str] = (), quota: tuple[Callable[[str], str], Callable[[str], int]] | None = None,
    ) -> Claim:
        """Lease up to ``n`` of ``keys`` (taken in order) to ``owner``: those neither stored nor
        leased by a live owner (a lease is stale when its heartbeat is older than
        ``stale_after_s`` on the database's clock — default: the store's ``lease_stale_s`` — or its
        owner is dead on this host). One transaction, under the write lock, tried again whole on a
        transient fault; the keys after the ``n``-th claimed one are not examined. ``release``: the owner's
        leases to drop in the same transaction (episodes it has stored since its last claim: a
        stored episode is never claimed again, whoever holds its lease). ``quota``: (group of a key, most
        keys of a group to claim); a key of a full group is passed over, not examined."""
        stale_s = self.options.lease_stale_s if stale_after_s is None else stale_after_s
        return self._transaction(lambda conn: self._claim(conn, experiment_id, keys, owner, n, stale_s, release, quota))

    def _claim(
        self, conn: Connection, experiment_id: str, keys: Sequence[str], owner: LeaseOwner, n: int, stale_after_s: float,
        release: Sequence[str], quota: tuple[Callable[[str], str], Callable[[str], int]] | None,
    ) -> Claim:
        out = Claim()
        left: dict[str, int] = {}
        now: float | None = None  # the database's clock: read with the first window, in the same statement
        window = max(64, 2 * n)
        self._release(conn, experiment_id, owner.id, list(release))
        for start in range(0, len(keys), window):
            if len(out.claimed) >= n:
                break
            part = [k for k in keys[start : start + window] if quota is None or left.get(quota[0](k), 1) > 0]
            if not part:  # every key of this window is of a full group: nothing to look up
                continue
            stored, leases, clock = self._window(conn, experiment_id, part, clock=now is None)
            now = clock if now is None else now
            assert now is not None
            fresh: list[dict[str, Any]] = []
            stale: list[str] = []
            for key in part:
                if len(out.claimed) >= n:
                    break
                group = quota[0](key) if quota is not None else ""
                if quota is not None:
                    if group not in left:
                        left[group] = quota[1](group)
                    if left[group] <= 0:
                        continue
                if key in stored:
                    out.stored.append(key)
                    continue
                lease = leases.get(key)
                if lease is not None and lease.owner != owner.id and not _stale(lease, now, stale_after_s, owner):
                    out.busy.append(key)
                    continue
                if lease is not None:
                    stale.append(key)
                if quota is not None:
                    left[group] -= 1
                fresh.append({"experiment_id": experiment_id, "episode_key": key, "owner": owner.id,
                              "pid": owner.pid, "host": owner.host, "claimed_at": now, "heartbeat_at": now})
                out.claimed.append(key)
            if stale:
                conn.execute(sa.delete(LEASES).where(
                    LEASES.c.experiment_id == experiment_id, LEASES.c.episode_key.in_(stale)
                ))
            if fresh:
                conn.execute(sa.insert(LEASES), fresh)
        return out

    def _window(self, conn: Connection, experiment_id: str, part: list[str], *, clock: bool
                ) -> tuple[set[str], dict[str, Any], float | None]:
        """What a claim needs to know of the keys ``part``, in one statement (one round trip): those stored, the
        leases on the others and, with ``clock``, the database's clock (:meth:`db_now_sql`)."""
        def blank(kind: Any) -> Any:
            return sa.cast(sa.null(), kind)

        parts: list[Any] = [
            sa.select(EPISODES.c.episode_key.label("episode_key"), sa.literal_column("0").label("kind"),
                      blank(sa.String).label("owner"), blank(sa.Integer).label("pid"), blank(sa.String).label("host"),
                      blank(sa.Float).label("heartbeat_at"))
            .where(EPISODES.c.experiment_id == experiment_id, EPISODES.c.episode_key.in_(part)),
            sa.select(LEASES.c.episode_key, sa.literal_column("1"), LEASES.c.owner, LEASES.c.pid, LEASES.c.host,
                      LEASES.c.heartbeat_at)
            .where(LEASES.c.experiment_id == experiment_id, LEASES.c.episode_key.in_(part)),
        ]
        if clock:  # the clock's row: its time in heartbeat_at
            parts.append(sa.select(blank(sa.String), sa.literal_column("2"), blank(sa.String), blank(sa.Integer),
                                   blank(sa.String), self.db_now_sql()))
        stored: set[str] = set()
        leases: dict[str, Any] = {}
        now: float | None = None
        for row in conn.execute(sa.union_all(*parts)):
            if row.kind == 0:
                stored.add(row.episode_key)
            elif row.kind == 1:
                leases[row.episode_key] = row
            else:
                now = float(row.heartbeat_at)
        return stored, leases, now

    def heartbeat(self, owner: LeaseOwner, *, retry: bool = True) -> int:
        """Refresh the heartbeat of every lease ``owner`` holds (the database's clock); return how many
        it holds. ``retry=False``: one attempt (a transient fault is :class:`StoreUnavailableError`)."""
        def beat(conn: Connection) -> int:
            return beat_leases(conn, owner.id, self.db_now_sql())
        return self._transaction(beat, retry=retry)

    def release(self, experiment_id: str, owner: LeaseOwner, keys: Iterable[str] | None = None, *,
                retry: bool = True) -> None:
        """Give up ``owner``'s leases (on ``keys``, or all it holds in the experiment)."""
        wanted = None if keys is None else list(keys)
        self._transaction(lambda conn: self._release(conn, experiment_id, owner.id, wanted), retry=retry)

    def prune_leases(self, experiment_id: str, *, retry: bool = True) -> int:
        """Drop every lease, whoever holds it, on an episode already stored (they mean nothing: a
        stored episode is never claimed again); e.g. those a killed run left. Returns how many."""
        def prune(conn: Connection) -> int:
            result = conn.execute(sa.delete(LEASES).where(LEASES.c.experiment_id == experiment_id, _stored_lease()))
            return int(result.rowcount or 0)
        return self._transaction(prune, retry=retry)

    def drop_dead_leases(self, experiment_id: str, owner: LeaseOwner) -> int:
        """What a run does as it starts: drop the leases on episodes already stored (:meth:`prune_leases`)
        and every lease of an owner dead on ``owner``'s host (pid gone, a zombie, or reused), wherever
        its episode is in the grid — they are taken over at once, not when the claims reach them or
        their heartbeat grows old. One transaction. Returns how many leases went."""
        def drop(conn: Connection) -> int:
            gone = int(conn.execute(sa.delete(LEASES).where(
                LEASES.c.experiment_id == experiment_id, _stored_lease()
            )).rowcount or 0)
            here = conn.execute(sa.select(LEASES.c.owner, LEASES.c.pid, LEASES.c.host).distinct().where(
                LEASES.c.experiment_id == experiment_id, LEASES.c.host == owner.host, LEASES.c.owner != owner.id
            )).all()
            dead = [row.owner for row in here if _owner_dead(row, owner)]
            for i in range(0, len(dead), 500):
                gone += int(conn.execute(sa.delete(LEASES).where(
                    LEASES.c.experiment_id == experiment_id, LEASES.c.owner.in_(dead[i : i + 500])
                )).rowcount or 0)
            return gone
        return self._transaction(drop)

    @staticmethod
    def _release(conn: Connection, experiment_id: str, owner: str | None, keys: list[str] | None) -> None:
        release_leases(conn, experiment_id, owner, keys)

    def leases(self, experiment_id: str | None = None) -> list[dict[str, Any]]:
        """The leases held now (for tests and diagnostics)."""
        q = sa.select(LEASES).order_by(LEASES.c.experiment_id, LEASES.c.episode_key)
        if experiment_id is not None:
            q = q.where(LEASES.c.experiment_id == experiment_id)
        return self._read(lambda conn: [dict(r) for r in conn.execute(q).mappings()])


def _stored_lease() -> Any:
    """The condition "the lease's episode is stored", looked up per lease in the episodes' unique index (a store of
    a million episodes and a few leases: a few lookups, not a list of a million keys)."""
    return sa.exists().where(EPISODES.c.experiment_id == LEASES.c.experiment_id,
                             EPISODES.c.episode_key == LEASES.c.episode_key)


def _owner_dead(lease: Any, owner: LeaseOwner) -> bool:
    """Whether the owner of ``lease`` is a process of ``owner``'s host that is gone: no such pid, a
    zombie (killed, not yet reaped: a signal to it still succeeds), or a pid now another process's
    (its start time differs from the one in the lease owner's token). Only a lease of this very host
    identity (:func:`~causalplan.processes.same_host`) is judged by its pid."""
    if lease.host != owner.host:
        return False
    return owner_gone(str(lease.host), int(lease.pid), str(lease.owner))


def owner_gone(host: str, pid: int, owner_id: str) -> bool:
    """Whether the lease owner ``owner_id`` (of ``host`` and ``pid``) is known to be gone: it ran on this host
    identity and its process is gone (what ``status`` shows, and what a run takes over at once)."""
    if not same_host(host):
        return False
    started = owner_id.rsplit(":", 1)[-1].partition(".")[2]
    return is_gone(pid, started)


def _stale(lease: Any, now: float, stale_after_s: float, owner: LeaseOwner) -> bool:
    """A lease whose heartbeat is too old (``now``: the database's clock), or whose owner is dead on this host."""
    if now - float(lease.heartbeat_at) > stale_after_s:
        return True
    return _owner_dead(lease, owner)
