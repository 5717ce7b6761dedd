"""The elicitations side table: the causal models an LLM wrote for a grid's ``llm:SPEC`` values
(:mod:`causalplan.experiments.elicitations` writes and reads them through these methods)."""

from __future__ import annotations

import json
from typing import Any

import sqlalchemy as sa
from sqlalchemy.engine import Connection
from sqlalchemy.exc import IntegrityError

from causalplan.errors import ConfigError
from causalplan.experiments.store.base import StoreBase, now_iso
from causalplan.experiments.store.schema import ELICITATION_JSON_COLUMNS, ELICITATIONS


class ElicitationStore(StoreBase):
    """The store's elicited causal models (table ``elicitations``)."""

    @staticmethod
    def _elicitation_where(experiment_id: str, obj: str, task: str, spec: str, seed: int) -> Any:
        t = ELICITATIONS.c
        return sa.and_(t.experiment_id == experiment_id, t.object == obj, t.task == str(task), t.spec == spec,
                       t.seed == int(seed))

    @staticmethod
    def _elicitation_row(row: Any) -> dict[str, Any]:
        out = dict(row)
        for name in ELICITATION_JSON_COLUMNS:
            out[name] = json.loads(out[name])
        return out

    def elicitation(self, experiment_id: str, obj: str, task: str, spec: str, seed: int) -> dict[str, Any] | None:
        """The stored elicitation of ``llm:SPEC`` for ``obj`` and ``task`` at ``seed`` (JSON columns decoded), or None."""
        q = sa.select(ELICITATIONS).where(self._elicitation_where(experiment_id, obj, task, spec, seed))
        row = self._read(lambda conn: conn.execute(q).mappings().first())
        return None if row is None else self._elicitation_row(row)

    def add_elicitation(self, row: dict[str, Any]) -> dict[str, Any]:
        """Store an elicitation (the table's columns; JSON ones as values) unless one is stored for the same
        experiment, object, task, spec and seed; return the stored one — this, or the one another run wrote
        first (under the write lock, so two runs starting at once plan with the same model)."""
        values: dict[str, Any] = {c.name: row.get(c.name) for c in ELICITATIONS.columns if c.name not in ("id", "created_at")}
        for name in ELICITATION_JSON_COLUMNS:
            values[name] = json.dumps(values[name], sort_keys=True, ensure_ascii=False)
        values["created_at"] = now_iso()
        where = self._elicitation_where(values["experiment_id"], values["object"], values["task"], values["spec"],
                                        values["seed"])
        def insert(conn: Connection) -> None:
            if conn.execute(sa.select(ELICITATIONS.c.id).where(where)).first() is None:
                conn.execute(sa.insert(ELICITATIONS).values(**values))

        try:
            self._transaction(insert)
        except IntegrityError:  # a database without a write lock at BEGIN: the other run's row stays
            pass
        stored = self.elicitation(values["experiment_id"], values["object"], values["task"], values["spec"], values["seed"])
        if stored is None:  # pragma: no cover - the row was just written
            raise ConfigError(f"cannot store the elicitation of llm:{values['spec']} in {self.url}")
        return stored

    def elicitations(self, experiment_id: str | None = None) -> list[dict[str, Any]]:
        """Stored elicitations (JSON columns decoded), by experiment, object, task, spec and seed."""
        t = ELICITATIONS.c
        q = sa.select(ELICITATIONS).order_by(t.experiment_id, t.object, t.task, t.spec, t.seed)
        if experiment_id is not None:
            q = q.where(t.experiment_id == experiment_id)
        def read(conn: Connection) -> list[dict[str, Any]]:
            if not sa.inspect(conn).has_table("elicitations"):  # a store not migrated yet
                return []
            return [self._elicitation_row(r) for r in conn.execute(q).mappings()]
        return self._read(read)

