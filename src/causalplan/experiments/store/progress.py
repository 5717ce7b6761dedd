"""Read-only queries for ``causalplan status`` (:mod:`causalplan.experiments.progress`): episodes stored per
experiment and the times they were stored (the leases held now: :meth:`LeaseStore.leases`)."""

from __future__ import annotations

import sqlalchemy as sa

from causalplan.experiments.store.base import StoreBase
from causalplan.experiments.store.schema import EPISODES


def stored_counts(store: StoreBase) -> dict[str, int]:
    """Experiment id -> episodes stored."""
    q = sa.select(EPISODES.c.experiment_id, sa.func.count()).group_by(EPISODES.c.experiment_id)
    with store.engine.connect() as conn:
        return {str(r[0]): int(r[1]) for r in conn.execute(q)}


def stored_times(store: StoreBase, experiment_id: str, *, since: str | None, first_only: bool = False) -> list[str]:
    """When the experiment's episodes were stored (``created_at``, ISO UTC), those at or after ``since``,
    oldest first; ``first_only``: the oldest one alone."""
    c = EPISODES.c
    q = sa.select(c.created_at).where(c.experiment_id == experiment_id).order_by(c.created_at)
    if since is not None:
        q = q.where(c.created_at >= since)
    if first_only:
        q = q.limit(1)
    with store.engine.connect() as conn:
        return [str(r[0]) for r in conn.execute(q)]


def stored_by_planner(store: StoreBase, experiment_id: str) -> dict[str, int]:
    """Planner name -> episodes of the experiment stored."""
    c = EPISODES.c
    q = sa.select(c.planner, sa.func.count()).where(c.experiment_id == experiment_id).group_by(c.planner)
    with store.engine.connect() as conn:
        return {str(r[0]): int(r[1]) for r in conn.execute(q)}
