"""What an experiment's LLM requests cost: one row per answered request that was sent (``llm_spend``), written
by the process that paid for it (the runner's threads for HTTP endpoints, a worker process for the embedded
model), and the plans its runs started from (``llm_plans``). The budget of a run
(:mod:`causalplan.experiments.budget`) sums the first; ``causalplan status`` and the report read both.
Nothing here is a result: an episode's own calls are in its trajectory (``LLMCall``), whether it was stored or
not; this table also holds the requests of episodes that never finished (a budget stop, a kill)."""

from __future__ import annotations

import json
from collections.abc import Iterable
from dataclasses import asdict
from typing import Any

import sqlalchemy as sa

from causalplan.experiments.store.base import StoreBase, now_iso
from causalplan.experiments.store.schema import PLANS, SPEND
from causalplan.llm.meter import PaidRequest, Spend


def _totals_query(experiment_id: str) -> Any:
    c = SPEND.c
    return sa.select(
        sa.func.count(), sa.func.coalesce(sa.func.sum(c.prompt_tokens), 0),
        sa.func.coalesce(sa.func.sum(c.cached_prompt_tokens), 0), sa.func.coalesce(sa.func.sum(c.completion_tokens), 0),
        sa.func.coalesce(sa.func.sum(c.reasoning_tokens), 0), sa.func.coalesce(sa.func.sum(c.cost_usd), 0.0),
        sa.func.count().filter(c.cost_usd.is_(None)), sa.func.count().filter(c.estimated.is_(True)),
    ).where(c.experiment_id == experiment_id)


def _spend(row: Any) -> Spend:
    return Spend(int(row[0]), int(row[1]), int(row[2]), int(row[3]), int(row[4]), float(row[5]), int(row[6]), int(row[7]))


class SpendStore(StoreBase):
    """The store's ``llm_spend`` and ``llm_plans`` tables."""

    def add_spend(self, experiment_id: str, entries: Iterable[PaidRequest]) -> None:
        rows = [{"experiment_id": experiment_id, **asdict(e)} for e in entries]
        if rows:
            self._transaction(lambda conn: conn.execute(sa.insert(SPEND), rows))

    def spend(self, experiment_id: str) -> Spend:
        """Everything the experiment's runs paid for (every run, host and process)."""
        q = _totals_query(experiment_id)
        return self._read(lambda conn: _spend(conn.execute(q).one()))

    def spend_by_model(self, experiment_id: str) -> dict[tuple[str, str], Spend]:
        """What was paid per (backend, model requested)."""
        c = SPEND.c
        q = _totals_query(experiment_id).add_columns(c.backend, c.model).group_by(c.backend, c.model)
        rows = self._read(lambda conn: conn.execute(q).all())
        return {(str(r[8]), str(r[9])): _spend(r) for r in rows}

    def spend_keys(self, experiment_id: str) -> dict[str, int]:
        """How many times each request (its cache key) was paid for: more than once is a request paid twice."""
        c = SPEND.c
        q = sa.select(c.key, sa.func.count()).where(c.experiment_id == experiment_id).group_by(c.key)
        return self._read(lambda conn: {str(k): int(n) for k, n in conn.execute(q)})

    def add_plan(self, experiment_id: str, config_hash: str, plan: dict[str, Any]) -> None:
        row = {"experiment_id": experiment_id, "config_hash": config_hash, "plan": json.dumps(plan, sort_keys=True),
               "created_at": now_iso()}
        self._transaction(lambda conn: conn.execute(sa.insert(PLANS).values(**row)))

    def latest_plan(self, experiment_id: str) -> dict[str, Any] | None:
        """The newest plan stored for the experiment (None: no run stored one)."""
        q = sa.select(PLANS.c.plan).where(PLANS.c.experiment_id == experiment_id).order_by(PLANS.c.id.desc()).limit(1)
        row = self._read(lambda conn: conn.execute(q).first())
        return None if row is None else dict(json.loads(row[0]))
