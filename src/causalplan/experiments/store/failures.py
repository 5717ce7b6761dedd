"""Episodes that could not be played: their worker process or node died on every try (the Ray executor's
lost episodes, :mod:`causalplan.experiments.ray_executor`). One row per (experiment, episode key), the
latest failure: the error, the host and pid of the run, when. A failure is a note for ``causalplan status``
and the run's summary, never a result: the episode stays unplayed, and a rerun plays it; once it is
stored, its failure no longer shows (:func:`failures` leaves stored episodes out).
"""

from __future__ import annotations

from typing import Any

import sqlalchemy as sa

from causalplan.experiments.store.base import StoreBase, now_iso
from causalplan.experiments.store.schema import EPISODES, FAILURES

#: Longest error text kept.
MAX_ERROR_CHARS = 2000


def record_failure(store: StoreBase, experiment_id: str, key: str, error: str, *, host: str, pid: int) -> None:
    """Note that ``key`` failed (replacing an earlier note of it), in one transaction."""
    row = {"experiment_id": experiment_id, "episode_key": key, "error": error[:MAX_ERROR_CHARS], "host": host,
           "pid": pid, "failed_at": now_iso()}
    with store.engine.begin() as conn:
        conn.execute(sa.delete(FAILURES).where(FAILURES.c.experiment_id == experiment_id, FAILURES.c.episode_key == key))
        conn.execute(sa.insert(FAILURES).values(**row))


def failures(store: StoreBase, experiment_id: str | None = None) -> list[dict[str, Any]]:
    """The noted failures of episodes still not stored, by experiment and key ([] for a store without the table)."""
    t = FAILURES.c
    stored = sa.select(EPISODES.c.episode_key).where(EPISODES.c.experiment_id == t.experiment_id)
    q = sa.select(FAILURES).where(t.episode_key.not_in(stored)).order_by(t.experiment_id, t.episode_key)
    if experiment_id is not None:
        q = q.where(t.experiment_id == experiment_id)
    with store.engine.connect() as conn:
        if not sa.inspect(conn).has_table(FAILURES.name):
            return []
        return [dict(r) for r in conn.execute(q).mappings()]
