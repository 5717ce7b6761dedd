"""Claims and leases: how several runs (processes or machines) on one store share a grid.

A lease is taken before an episode is played and deleted in the transaction that stores it; one
whose heartbeat is older than the stale time, or whose owner's pid is dead on this host, is stale
and may be claimed again, so no run plays an episode another is playing or has stored."""

from __future__ import annotations

import os
import socket
import time
import uuid
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

import sqlalchemy as sa
from sqlalchemy.engine import Connection

from causalplan.experiments.store.base import StoreBase
from causalplan.experiments.store.schema import EPISODES, LEASES


@dataclass(frozen=True)
class LeaseOwner:
    """Who holds a lease: this process (``token`` tells two runs of one process apart)."""

    host: str = field(default_factory=socket.gethostname)
    pid: int = field(default_factory=os.getpid)
    token: str = field(default_factory=lambda: uuid.uuid4().hex[:12])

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
        self, experiment_id: str, keys: Sequence[str], owner: LeaseOwner, *, n: int, stale_after_s: float,
        release: Sequence[str] = (), quota: tuple[Callable[[str], str], Callable[[str], int]] | None = None,
    ) -> Claim:
        """Lease up to ``n`` of ``keys`` (taken in order) to ``owner``: those neither stored nor
        leased by a live owner (a lease is stale when its heartbeat is older than
        ``stale_after_s``, or its pid is dead on this host). One transaction, under the write
        lock; the keys after the ``n``-th claimed one are not examined. ``release``: the owner's
        leases to drop in the same transaction (episodes it has stored since its last claim: a
        stored episode is never claimed again, whoever holds its lease). ``quota``: (group of a key, most
        keys of a group to claim); a key of a full group is passed over, not examined."""
        out = Claim()
        left: dict[str, int] = {}
        now = time.time()
        window = max(64, 2 * n)
        with self._write() as conn:
            self._release(conn, experiment_id, owner.id, list(release))
            for start in range(0, len(keys), window):
                if len(out.claimed) >= n:
                    break
                part = [k for k in keys[start : start + window] if quota is None or left.get(quota[0](k), 1) > 0]
                if not part:  # every key of this window is of a full group: nothing to look up
                    continue
                stored = {r[0] for r in conn.execute(
                    sa.select(EPISODES.c.episode_key).where(
                        EPISODES.c.experiment_id == experiment_id, EPISODES.c.episode_key.in_(part)
                    )
                )}
                leases = {r.episode_key: r for r in conn.execute(
                    sa.select(LEASES).where(LEASES.c.experiment_id == experiment_id, LEASES.c.episode_key.in_(part))
                )}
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

    def heartbeat(self, owner: LeaseOwner) -> int:
        """Refresh the heartbeat of every lease ``owner`` holds; return how many it holds."""
        with self._write() as conn:
            result = conn.execute(sa.update(LEASES).where(LEASES.c.owner == owner.id).values(heartbeat_at=time.time()))
        return int(result.rowcount or 0)

    def release(self, experiment_id: str, owner: LeaseOwner, keys: Iterable[str] | None = None) -> None:
        """Give up ``owner``'s leases (on ``keys``, or all it holds in the experiment)."""
        with self._write() as conn:
            self._release(conn, experiment_id, owner.id, None if keys is None else list(keys))

    def prune_leases(self, experiment_id: str) -> int:
        """Drop every lease, whoever holds it, on an episode already stored (they mean nothing: a
        stored episode is never claimed again); e.g. those a killed run left. Returns how many."""
        stored = sa.select(EPISODES.c.episode_key).where(EPISODES.c.experiment_id == experiment_id)
        with self._write() as conn:
            result = conn.execute(sa.delete(LEASES).where(
                LEASES.c.experiment_id == experiment_id, LEASES.c.episode_key.in_(stored)
            ))
        return int(result.rowcount or 0)

    @staticmethod
    def _release(conn: Connection, experiment_id: str, owner: str | None, keys: list[str] | None) -> None:
        if owner is None:
            return
        q = sa.delete(LEASES).where(LEASES.c.experiment_id == experiment_id, LEASES.c.owner == owner)
        if keys is None:
            conn.execute(q)
            return
        for i in range(0, len(keys), 500):
            conn.execute(q.where(LEASES.c.episode_key.in_(keys[i : i + 500])))

    def leases(self, experiment_id: str | None = None) -> list[dict[str, Any]]:
        """The leases held now (for tests and diagnostics)."""
        q = sa.select(LEASES).order_by(LEASES.c.experiment_id, LEASES.c.episode_key)
        if experiment_id is not None:
            q = q.where(LEASES.c.experiment_id == experiment_id)
        with self.engine.connect() as conn:
            return [dict(r) for r in conn.execute(q).mappings()]


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:  # PermissionError: someone else's live process
        return True
    return True


def _stale(lease: Any, now: float, stale_after_s: float, owner: LeaseOwner) -> bool:
    """A lease whose heartbeat is too old, or whose owner's pid is gone from this host."""
    if now - float(lease.heartbeat_at) > stale_after_s:
        return True
    return bool(lease.host == owner.host and not _pid_alive(int(lease.pid)))
