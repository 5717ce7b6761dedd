"""The results store: one row per episode, in SQLite by default or any SQLAlchemy database.

Tables
- ``migrations``: the names of the schema migrations applied, in order. Migrations are
  named, append-only functions (:data:`MIGRATIONS`); never edit one that has shipped, add
  the next instead.
- ``experiments``: one row per experiment id (the config's ``name``) with its config hash
  and the config itself. A store refuses a config whose hash differs from the stored one
  for the same id.
- ``episodes``: one row per episode — experiment id, config hash, episode key, object, task,
  planner and label, fault, run index, seed, both rewards and percents, steps, the full
  trajectory with each step's decision log (JSON), LLM tokens, time spent, planner settings
  and provenance (package versions, git commit). ``(experiment_id, episode_key)`` is unique.

Writes are transactional: a batch of finished episodes is committed together, so a killed
run loses only the episodes that were still in flight.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import sqlalchemy as sa
from sqlalchemy.engine import Connection, Engine
from sqlalchemy.exc import IntegrityError, SQLAlchemyError

from causalplan.errors import ConfigError
from causalplan.experiments.config import Experiment

# ----- the schema, as the migrations leave it -------------------------------------------
metadata = sa.MetaData()

MIGRATIONS_TABLE = sa.Table(
    "migrations",
    metadata,
    sa.Column("name", sa.String(200), primary_key=True),
    sa.Column("applied_at", sa.String(40), nullable=False),
)

def _schema_v1(md: sa.MetaData) -> tuple[sa.Table, sa.Table]:
    """The tables as migration m001 creates them (frozen: later migrations alter, never edit this)."""
    experiments = sa.Table(
        "experiments",
        md,
        sa.Column("id", sa.String(200), primary_key=True),
        sa.Column("config_hash", sa.String(64), nullable=False),
        sa.Column("config", sa.Text, nullable=False),
        sa.Column("created_at", sa.String(40), nullable=False),
    )

    episodes = sa.Table(
        "episodes",
        md,
        sa.Column("id", sa.Integer, primary_key=True, autoincrement=True),
        sa.Column("experiment_id", sa.String(200), sa.ForeignKey("experiments.id"), nullable=False),
        sa.Column("config_hash", sa.String(64), nullable=False),
        sa.Column("episode_key", sa.String(500), nullable=False),
        sa.Column("object", sa.String(200), nullable=False),
        sa.Column("task", sa.String(40), nullable=False),
        sa.Column("planner", sa.String(100), nullable=False),
        sa.Column("planner_label", sa.String(200), nullable=False),
        sa.Column("fault", sa.String(200)),
        sa.Column("run_index", sa.Integer, nullable=False),
        sa.Column("seed", sa.BigInteger, nullable=False),
        sa.Column("steps", sa.Integer, nullable=False),
        sa.Column("terminal", sa.Boolean, nullable=False),
        sa.Column("reward", sa.Integer, nullable=False),
        sa.Column("max_reward", sa.Integer, nullable=False),
        sa.Column("reward_pct", sa.Float, nullable=False),
        sa.Column("basu_reward", sa.Integer, nullable=False),
        sa.Column("basu_max_reward", sa.Integer, nullable=False),
        sa.Column("basu_reward_pct", sa.Float, nullable=False),
        sa.Column("trajectory", sa.Text, nullable=False),
        sa.Column("prompt_tokens", sa.Integer, nullable=False),
        sa.Column("completion_tokens", sa.Integer, nullable=False),
        sa.Column("elapsed_s", sa.Float, nullable=False),
        sa.Column("planner_s", sa.Float, nullable=False),
        sa.Column("llm_s", sa.Float, nullable=False),
        sa.Column("planner_settings", sa.Text, nullable=False),
        sa.Column("provenance", sa.Text, nullable=False),
        sa.Column("created_at", sa.String(40), nullable=False),
        sa.UniqueConstraint("experiment_id", "episode_key", name="uq_episode"),
    )
    return experiments, episodes


#: The current schema, for queries: v1 plus what later migrations add (append columns here
#: when a migration adds them).
EXPERIMENTS, EPISODES = _schema_v1(metadata)

#: Columns that differ between two runs of the same config (timing and provenance).
VOLATILE_COLUMNS = ("id", "elapsed_s", "planner_s", "llm_s", "provenance", "created_at")
JSON_COLUMNS = ("trajectory", "planner_settings", "provenance")


# ----- migrations (append only) -----------------------------------------------------------
def _m001_initial(conn: Connection) -> None:
    """experiments and episodes tables."""
    experiments, episodes = _schema_v1(sa.MetaData())
    experiments.create(conn, checkfirst=True)
    episodes.create(conn, checkfirst=True)


def _m002_episode_cell_index(conn: Connection) -> None:
    """An index for the report's per-cell queries."""
    conn.execute(sa.text(
        "CREATE INDEX IF NOT EXISTS ix_episodes_cell ON episodes (experiment_id, planner_label, object, task)"
    ))


MIGRATIONS: list[tuple[str, Callable[[Connection], None]]] = [
    ("m001_initial", _m001_initial),
    ("m002_episode_cell_index", _m002_episode_cell_index),
]


def _now() -> str:
    return datetime.now(UTC).isoformat(timespec="milliseconds")


def store_url(store: str | Path) -> str:
    """A SQLAlchemy URL as is; a file path becomes ``sqlite:///ABSOLUTE_PATH`` (folders created)."""
    text = str(store)
    if "://" in text:
        return text
    path = Path(text).expanduser().resolve()
    path.parent.mkdir(parents=True, exist_ok=True)
    return f"sqlite:///{path}"


@dataclass
class StoredExperiment:
    id: str
    config_hash: str
    config: dict[str, Any]
    created_at: str


class Store:
    """Open (creating and migrating as needed) the results store at a path or URL."""

    def __init__(self, store: str | Path, *, migrate: bool = True):
        self.url = store_url(store)
        try:
            self.engine: Engine = sa.create_engine(self.url, future=True)
        except (SQLAlchemyError, ImportError, ValueError) as exc:
            raise ConfigError(f"cannot open the results store {store!s}: {exc}") from None
        if self.engine.dialect.name == "sqlite":
            sa.event.listen(self.engine, "connect", _sqlite_pragmas)
        if migrate:
            self.migrate()

    # ----- schema ---------------------------------------------------------------------
    def applied_migrations(self) -> list[str]:
        with self.engine.connect() as conn:
            if not sa.inspect(conn).has_table("migrations"):
                return []
            return [r[0] for r in conn.execute(sa.select(MIGRATIONS_TABLE.c.name))]

    def migrate(self, upto: str | None = None) -> list[str]:
        """Apply the migrations not yet applied (each in its own transaction); return their names."""
        done: list[str] = []
        try:
            with self.engine.begin() as conn:
                MIGRATIONS_TABLE.create(conn, checkfirst=True)
            applied = set(self.applied_migrations())
            for name, fn in MIGRATIONS:
                if name not in applied:
                    with self.engine.begin() as conn:
                        fn(conn)
                        conn.execute(sa.insert(MIGRATIONS_TABLE).values(name=name, applied_at=_now()))
                    done.append(name)
                if name == upto:
                    break
        except SQLAlchemyError as exc:
            raise ConfigError(f"cannot prepare the results store {self.url}: {exc}") from None
        return done

    # ----- experiments ----------------------------------------------------------------
    def experiment(self, experiment_id: str) -> StoredExperiment | None:
        with self.engine.connect() as conn:
            row = conn.execute(sa.select(EXPERIMENTS).where(EXPERIMENTS.c.id == experiment_id)).mappings().first()
        if row is None:
            return None
        return StoredExperiment(row["id"], row["config_hash"], json.loads(row["config"]), row["created_at"])

    def experiments(self) -> list[StoredExperiment]:
        with self.engine.connect() as conn:
            rows = conn.execute(sa.select(EXPERIMENTS).order_by(EXPERIMENTS.c.created_at)).mappings().all()
        return [StoredExperiment(r["id"], r["config_hash"], json.loads(r["config"]), r["created_at"]) for r in rows]

    def register(self, experiment: Experiment) -> StoredExperiment:
        """Record the experiment, or check that the stored one has the same config hash."""
        stored = self.experiment(experiment.name)
        if stored is not None:
            if stored.config_hash != experiment.config_hash:
                raise ConfigError(
                    f"{experiment.source}: the store {self.url} already holds experiment {experiment.name!r} "
                    f"with config hash {stored.config_hash} (from {stored.config.get('source')}), but this "
                    f"config hashes to {experiment.config_hash}; its episodes would not match. Use another "
                    "--store, or give the changed config a new `name`."
                )
            return stored
        created = _now()
        with self.engine.begin() as conn:
            conn.execute(
                sa.insert(EXPERIMENTS).values(
                    id=experiment.name,
                    config_hash=experiment.config_hash,
                    config=json.dumps(experiment.to_json(), sort_keys=True),
                    created_at=created,
                )
            )
        return StoredExperiment(experiment.name, experiment.config_hash, experiment.to_json(), created)

    # ----- episodes -------------------------------------------------------------------
    def finished_keys(self, experiment_id: str) -> set[str]:
        with self.engine.connect() as conn:
            q = sa.select(EPISODES.c.episode_key).where(EPISODES.c.experiment_id == experiment_id)
            return {r[0] for r in conn.execute(q)}

    def count(self, experiment_id: str | None = None) -> int:
        q = sa.select(sa.func.count()).select_from(EPISODES)
        if experiment_id is not None:
            q = q.where(EPISODES.c.experiment_id == experiment_id)
        with self.engine.connect() as conn:
            return int(conn.execute(q).scalar_one())

    def add_episodes(self, experiment_id: str, config_hash: str, records: Iterable[dict[str, Any]]) -> int:
        """Insert finished episodes in one transaction; episodes already stored are skipped."""
        rows = [self._row(experiment_id, config_hash, r) for r in records]
        if not rows:
            return 0
        try:
            with self.engine.begin() as conn:
                conn.execute(sa.insert(EPISODES), rows)
            return len(rows)
        except IntegrityError:
            pass  # some were stored already (e.g. a retried task): insert the others one by one
        added = 0
        with self.engine.begin() as conn:
            for row in rows:
                try:
                    with conn.begin_nested():
                        conn.execute(sa.insert(EPISODES).values(**row))
                    added += 1
                except IntegrityError:
                    continue
        return added

    @staticmethod
    def _row(experiment_id: str, config_hash: str, record: dict[str, Any]) -> dict[str, Any]:
        row = {c.name: record.get(c.name) for c in EPISODES.columns if c.name not in ("id", "experiment_id")}
        for name in JSON_COLUMNS:
            row[name] = json.dumps(record.get(name), sort_keys=True)
        row.update(experiment_id=experiment_id, config_hash=config_hash, created_at=_now())
        return row

    def episodes(
        self, experiment_id: str | None = None, *, with_trajectory: bool = True, keys: Iterable[str] | None = None
    ) -> list[dict[str, Any]]:
        """Stored episodes (JSON columns decoded), ordered by episode key; optionally only ``keys``."""
        cols = [c for c in EPISODES.columns if with_trajectory or c.name != "trajectory"]
        base = sa.select(*cols).order_by(EPISODES.c.experiment_id, EPISODES.c.episode_key)
        if experiment_id is not None:
            base = base.where(EPISODES.c.experiment_id == experiment_id)
        wanted = sorted(set(keys)) if keys is not None else None
        queries = [base] if wanted is None else [
            base.where(EPISODES.c.episode_key.in_(wanted[i : i + 500])) for i in range(0, len(wanted), 500)
        ]
        rows: list[dict[str, Any]] = []
        with self.engine.connect() as conn:
            for q in queries:
                rows.extend(dict(r) for r in conn.execute(q).mappings())
        if wanted is not None:
            rows.sort(key=lambda r: (r["experiment_id"], r["episode_key"]))
        for row in rows:
            for name in JSON_COLUMNS:
                if name in row:
                    row[name] = json.loads(row[name])
        return rows

    def close(self) -> None:
        self.engine.dispose()

    def __enter__(self) -> Store:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _sqlite_pragmas(dbapi_conn: Any, _record: Any) -> None:
    cur = dbapi_conn.cursor()
    cur.execute("PRAGMA journal_mode=WAL")
    cur.execute("PRAGMA synchronous=NORMAL")
    cur.execute("PRAGMA busy_timeout=30000")
    cur.execute("PRAGMA foreign_keys=ON")
    cur.close()
