"""Experiments and episodes: registering a config, storing finished episodes (one transaction a
batch), and reading them back as rows or typed records."""

from __future__ import annotations

import json
from collections.abc import Callable, Iterable, Iterator, Sequence
from contextlib import AbstractContextManager
from dataclasses import dataclass
from typing import Any

import sqlalchemy as sa
from sqlalchemy.engine import Connection
from sqlalchemy.exc import IntegrityError

from causalplan.errors import ConfigError
from causalplan.experiments.config import Experiment
from causalplan.experiments.store.base import StoreBase, now_iso
from causalplan.experiments.store.leases import beat_leases, release_leases
from causalplan.experiments.store.schema import EPISODES, EXPERIMENTS, JSON_COLUMNS
from causalplan.planners.record import EpisodeRecord
from causalplan.redact import redact_json


@dataclass
class StoredExperiment:
    id: str
    config_hash: str
    config: dict[str, Any]
    created_at: str


class EpisodeStore(StoreBase):
    """The store's experiments and episodes (tables ``experiments`` and ``episodes``)."""

    def experiment(self, experiment_id: str) -> StoredExperiment | None:
        q = sa.select(EXPERIMENTS).where(EXPERIMENTS.c.id == experiment_id)
        row = self._read(lambda conn: conn.execute(q).mappings().first())
        if row is None:
            return None
        return StoredExperiment(row["id"], row["config_hash"], json.loads(row["config"]), row["created_at"])

    def experiments(self) -> list[StoredExperiment]:
        q = sa.select(EXPERIMENTS).order_by(EXPERIMENTS.c.created_at)
        rows = self._read(lambda conn: conn.execute(q).mappings().all())
        return [StoredExperiment(r["id"], r["config_hash"], json.loads(r["config"]), r["created_at"]) for r in rows]

    def register(self, experiment: Experiment) -> StoredExperiment:
        """Record the experiment, or check that the stored one has the same config hash (under the
        write lock, so two runs starting at once agree on one row)."""
        def register() -> StoredExperiment:
            try:
                with self._write() as conn:
                    return self._register(conn, experiment)
            except IntegrityError:  # a database without a write lock at BEGIN: the other run won, compare
                with self._write() as conn:
                    return self._register(conn, experiment)
        return self._retrying(register)

    def _register(self, conn: Connection, experiment: Experiment) -> StoredExperiment:
        row = conn.execute(sa.select(EXPERIMENTS).where(EXPERIMENTS.c.id == experiment.name)).mappings().first()
        stored = None if row is None else StoredExperiment(
            row["id"], row["config_hash"], json.loads(row["config"]), row["created_at"]
        )
        if stored is None:
            created = now_iso()
            conn.execute(
                sa.insert(EXPERIMENTS).values(
                    id=experiment.name,
                    config_hash=experiment.config_hash,
                    config=json.dumps(experiment.to_json(), sort_keys=True),
                    created_at=created,
                )
            )
            return StoredExperiment(experiment.name, experiment.config_hash, experiment.to_json(), created)
        if stored.config_hash not in (experiment.config_hash, experiment.legacy_config_hash):
            raise ConfigError(
                f"{experiment.source}: the store {self.url} already holds experiment {experiment.name!r} "
                f"with config hash {stored.config_hash} (from {stored.config.get('source')}), but this "
                f"config hashes to {experiment.config_hash}; its episodes would not match. Use another "
                "--store, or give the changed config a new `name`."
            )
        if stored.config_hash != experiment.config_hash:  # hashed with its operational options (before they were not)
            config = {**stored.config, "config_hash": experiment.config_hash}
            conn.execute(sa.update(EXPERIMENTS).where(EXPERIMENTS.c.id == experiment.name)
                         .values(config_hash=experiment.config_hash, config=json.dumps(config, sort_keys=True)))
            stored = StoredExperiment(stored.id, experiment.config_hash, config, stored.created_at)
        return stored

    def finished_keys(self, experiment_id: str) -> set[str]:
        q = sa.select(EPISODES.c.episode_key).where(EPISODES.c.experiment_id == experiment_id)
        return self._read(lambda conn: {r[0] for r in conn.execute(q)})

    def count(self, experiment_id: str | None = None) -> int:
        q = sa.select(sa.func.count()).select_from(EPISODES)
        if experiment_id is not None:
            q = q.where(EPISODES.c.experiment_id == experiment_id)
        return self._read(lambda conn: int(conn.execute(q).scalar_one()))

    def add_episodes(
        self, experiment_id: str, config_hash: str, records: Iterable[dict[str, Any] | EpisodeRecord], *,
        guard: Callable[[], AbstractContextManager[Any]] | None = None, release: str | None = None,
        beat: bool = False, retry: bool = True,
    ) -> int:
        """Insert finished episodes (store rows or records) in one transaction; episodes already stored are skipped.

        On a transient database fault the whole insert is tried again (a commit whose answer was lost is
        found stored and skipped; ``retry=False``: one attempt). ``guard``: a context each attempt runs in (see
        :meth:`_transaction`). ``release``: a lease owner's id whose leases on these episodes go in the same
        transaction (a stored episode is never claimed again); with ``beat``, the heartbeat of every other lease it
        holds is refreshed in that transaction too (:meth:`heartbeat`, without a transaction of its own)."""
        rows = [self._row(experiment_id, config_hash, r.to_row() if isinstance(r, EpisodeRecord) else r) for r in records]
        if not rows:
            return 0
        keys = [row["episode_key"] for row in rows]

        def insert() -> int:
            try:
                with self._write() as conn:
                    conn.execute(sa.insert(EPISODES), rows)
                    release_leases(conn, experiment_id, release, keys)
                    if beat and release is not None:
                        beat_leases(conn, release, self.db_now_sql())
                return len(rows)
            except IntegrityError:
                pass  # some were stored already (e.g. a retried task): insert the others one by one
            added = 0
            with self._write() as conn:
                for row in rows:
                    try:
                        with conn.begin_nested():
                            conn.execute(sa.insert(EPISODES).values(**row))
                        added += 1
                    except IntegrityError:
                        continue
                release_leases(conn, experiment_id, release, keys)
                if beat and release is not None:
                    beat_leases(conn, release, self.db_now_sql())
            return added
        return self._retrying(insert, guard=guard, retry=retry)

    @staticmethod
    def _row(experiment_id: str, config_hash: str, record: dict[str, Any]) -> dict[str, Any]:
        row = {c.name: record.get(c.name) for c in EPISODES.columns if c.name not in ("id", "experiment_id")}
        for name in JSON_COLUMNS:
            value = record.get(name)
            if name in ("planner_settings", "provenance"):
                row[name] = _redacted_json(value)  # no credentials in the store (base_url with user:pass@...)
                continue
            row[name] = json.dumps(value, sort_keys=True)
        row.update(experiment_id=experiment_id, config_hash=config_hash, created_at=now_iso())
        return row

    def episodes(
        self, experiment_id: str | None = None, *, with_trajectory: bool = True, keys: Iterable[str] | None = None
    ) -> list[dict[str, Any]]:
        """Stored episodes (JSON columns decoded), ordered by episode key; optionally only ``keys``.
        ``with_trajectory=False`` leaves out the steps and the initial belief (the summary columns only). The JSON
        values most rows repeat (:data:`SHARED_JSON_COLUMNS`: a planner's settings, the provenance…) are decoded
        once per text and shared by the rows that hold it: read them, do not change them in place."""
        cols = [c for c in EPISODES.columns if with_trajectory or c.name not in ("trajectory", "initial_belief")]
        base = sa.select(*cols).order_by(EPISODES.c.experiment_id, EPISODES.c.episode_key)
        if experiment_id is not None:
            base = base.where(EPISODES.c.experiment_id == experiment_id)
        wanted = sorted(set(keys)) if keys is not None else None
        queries = [base] if wanted is None else [
            base.where(EPISODES.c.episode_key.in_(wanted[i : i + 500])) for i in range(0, len(wanted), 500)
        ]
        def read(conn: Connection) -> list[dict[str, Any]]:
            return [dict(r) for q in queries for r in conn.execute(q).mappings()]
        rows = self._read(read)
        if wanted is not None:
            rows.sort(key=lambda r: (r["experiment_id"], r["episode_key"]))
        shared: dict[str, Any] = {}
        for row in rows:
            for name in JSON_COLUMNS:
                if name in row:
                    row[name] = _decoded(row[name], shared if name in SHARED_JSON_COLUMNS else None)
        return rows

    def stream_episodes(
        self, experiment_id: str, columns: Sequence[str] | None = None, *, labels: Iterable[str] | None = None,
        batch: int = 2000,
    ) -> Iterator[dict[str, Any]]:
        """The stored episodes of ``experiment_id`` one at a time, in :meth:`episodes`' order (by episode key), read
        ``batch`` rows at a time (a server-side cursor on PostgreSQL): memory bounded by the batch, however many
        the experiment has. ``columns``: the columns to read (default: all but the steps and the initial belief);
        ``labels``: only these planner labels. JSON columns decoded as by :meth:`episodes` (the shared ones from a
        cache of bounded size: read them, do not change them). Not retried: a database error ends the stream."""
        names = list(columns) if columns is not None else [
            c.name for c in EPISODES.columns if c.name not in ("trajectory", "initial_belief")]
        q = (sa.select(*(EPISODES.c[n] for n in names)).where(EPISODES.c.experiment_id == experiment_id)
             .order_by(EPISODES.c.episode_key))
        if labels is not None:
            q = q.where(EPISODES.c.planner_label.in_(sorted(set(labels))))
        json_at = [(i, n, n in SHARED_JSON_COLUMNS) for i, n in enumerate(names) if n in JSON_COLUMNS]
        shared: dict[str, Any] = {}
        with self.engine.connect() as conn:
            result = conn.execution_options(yield_per=batch).execute(q)
            for r in result:
                values = list(r)
                for i, _, is_shared in json_at:
                    if is_shared and len(shared) > 1024:
                        shared.clear()
                    values[i] = _decoded(values[i], shared if is_shared else None)
                yield dict(zip(names, values, strict=True))

    def records(
        self, experiment_id: str | None = None, *, with_trajectory: bool = True, keys: Iterable[str] | None = None
    ) -> list[EpisodeRecord]:
        """Stored episodes as typed records (without the trajectory, ``steps`` is empty; the totals hold)."""
        return [EpisodeRecord.from_row(r) for r in self.episodes(experiment_id, with_trajectory=with_trajectory, keys=keys)]


#: JSON columns whose text most episodes of an experiment repeat: decoded once per distinct text by :meth:`episodes`.
SHARED_JSON_COLUMNS = ("planner_settings", "provenance", "causal_model", "initial_belief")


def _decoded(text: str | None, shared: dict[str, Any] | None) -> Any:
    """A JSON column's value (NULL: a column added later, such as ``axes``), from ``shared`` when decoded already."""
    if text is None:
        return None
    if shared is None:
        return json.loads(text)
    value = shared.get(text)
    if value is None:
        value = shared[text] = json.loads(text)
    return value


_REDACTED: dict[str, str] = {}


def _redacted_json(value: Any) -> str:
    """``json.dumps(redact_json(value))``, remembered by the value's JSON text: every episode of a planner
    stores the same settings and provenance, and redacting them each time cost a millisecond an episode."""
    text = json.dumps(value, sort_keys=True)
    done = _REDACTED.get(text)
    if done is None:
        if len(_REDACTED) > 512:
            _REDACTED.clear()
        done = _REDACTED[text] = json.dumps(redact_json(value), sort_keys=True)
    return done
