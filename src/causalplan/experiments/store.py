"""The results store: one row per episode, in SQLite by default or any SQLAlchemy database.

Tables
- ``migrations``: the names of the schema migrations applied, in order. Migrations are
  named, append-only functions (:data:`MIGRATIONS`); never edit one that has shipped, add
  the next instead.
- ``experiments``: one row per experiment id (the config's ``name``) with its config hash
  and the config itself. A store refuses a config whose hash differs from the stored one
  for the same id.
- ``episodes``: one row per episode, the store form of
  :class:`~causalplan.planners.record.EpisodeRecord` (:meth:`Store.records` reads them back as
  records) — experiment id, config hash, episode key, object, task, planner and label, fault, run
  index, seed, both rewards and percents, steps, the trajectory with each step's typed decision
  log (JSON), the initial belief and the causal model (JSON), LLM tokens, time spent, planner
  settings and provenance (package versions, git commit). ``(experiment_id, episode_key)`` is unique.

- ``episode_leases``: the episodes some run is playing now — experiment id, episode key, the
  owner (a token naming host and pid), its pid and host, when it claimed the episode and its
  last heartbeat. A lease is taken before an episode is played and deleted in the transaction
  that stores it; one whose heartbeat is older than the timeout, or whose owner's pid is dead
  on this host, is stale and may be claimed again. So several runs (processes or machines) on
  one store share a grid, and none plays an episode another is playing or has stored.

- ``assist_sessions`` / ``assist_steps``: sessions of the assistant (``causalplan assist`` and
  ``serve``: a planner playing against a person, no hidden truth) and their answered steps, written
  as they happen (:mod:`causalplan.assist.store`); the report shows them as episodes of kind ``assist``.

- ``elicitations``: the causal models an LLM wrote for an ``llm:SPEC`` value of a grid's causal-model
  axis, one row per (experiment, object, task, spec, seed) — the model in the authors' line format
  and its attribute digest, the prompts, the raw answers, what parsing made of them, and edge
  metrics against the expert model (:mod:`causalplan.experiments.elicitations`). Written once, when
  the grid first expands; a resumed or concurrent run plans with the stored model.

Writes are transactional: a batch of finished episodes is committed together, so a killed
run loses only the episodes that were still in flight. Concurrent starts are safe: on SQLite
every write transaction takes the write lock first (``BEGIN IMMEDIATE``, with a busy
timeout), and migrations and registration re-check what is there inside it; on PostgreSQL
they hold a transaction-level advisory lock.
"""

from __future__ import annotations

import json
import os
import socket
import sqlite3
import time
import uuid
from collections.abc import Callable, Iterable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import sqlalchemy as sa
from sqlalchemy.engine import Connection, Engine
from sqlalchemy.exc import IntegrityError, OperationalError, SQLAlchemyError

from causalplan.errors import ConfigError
from causalplan.experiments.config import Experiment
from causalplan.limits import short_list
from causalplan.planners.record import EpisodeRecord
from causalplan.redact import redact, redact_json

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
EPISODES.append_column(sa.Column("initial_belief", sa.Text))  # m003: B_0 of a factored-belief planner (JSON)
EPISODES.append_column(sa.Column("causal_model", sa.Text))  # m003: the causal model's name and source (JSON)
EPISODES.append_column(sa.Column("axes", sa.Text))  # m006: the episode's grid-axis values (JSON; causalplan.experiments.axes)

def _leases_v1(md: sa.MetaData) -> sa.Table:
    """The lease table as migration m004 creates it (frozen)."""
    return sa.Table(
        "episode_leases",
        md,
        sa.Column("experiment_id", sa.String(200), primary_key=True),
        sa.Column("episode_key", sa.String(500), primary_key=True),
        sa.Column("owner", sa.String(200), nullable=False, index=True),
        sa.Column("pid", sa.Integer, nullable=False),
        sa.Column("host", sa.String(255), nullable=False),
        sa.Column("claimed_at", sa.Float, nullable=False),
        sa.Column("heartbeat_at", sa.Float, nullable=False),
    )


LEASES = _leases_v1(metadata)


def _assist_v1(md: sa.MetaData) -> tuple[sa.Table, sa.Table]:
    """The assistant's tables as migration m005 creates them (frozen; :mod:`causalplan.assist.store`)."""
    sessions = sa.Table(
        "assist_sessions",
        md,
        sa.Column("id", sa.Integer, primary_key=True, autoincrement=True),
        sa.Column("object", sa.String(200), nullable=False),
        sa.Column("object_source", sa.String(1000), nullable=False),  # catalogue name, or the file it came from
        sa.Column("object_yaml", sa.Text),  # the object file's text (not for catalogue objects)
        sa.Column("task", sa.String(40), nullable=False),
        sa.Column("planner", sa.String(100), nullable=False),
        sa.Column("planner_options", sa.Text, nullable=False),  # JSON
        sa.Column("planner_settings", sa.Text, nullable=False),  # JSON
        sa.Column("causal_model", sa.Text, nullable=False),  # JSON: name, source, attribute labels
        sa.Column("initial_belief", sa.Text),  # JSON
        sa.Column("seed", sa.BigInteger, nullable=False),
        sa.Column("status", sa.String(20), nullable=False),  # ongoing | solved | unsolved
        sa.Column("steps", sa.Integer, nullable=False),
        sa.Column("reward", sa.Integer, nullable=False),
        sa.Column("pending", sa.Text),  # JSON: the suggestion shown and not yet answered
        sa.Column("revision", sa.Integer, nullable=False),  # +1 on every write (optimistic concurrency)
        sa.Column("created_at", sa.String(40), nullable=False),
        sa.Column("updated_at", sa.String(40), nullable=False),
    )
    steps = sa.Table(
        "assist_steps",
        md,
        sa.Column("session_id", sa.Integer, sa.ForeignKey("assist_sessions.id", ondelete="CASCADE"), primary_key=True),
        sa.Column("position", sa.Integer, primary_key=True),
        sa.Column("answer", sa.String(10), nullable=False),  # y | n | s | d, or auto (a wasted step, not asked)
        sa.Column("step", sa.Text, nullable=False),  # JSON: the Step record
        sa.Column("created_at", sa.String(40), nullable=False),
    )
    return sessions, steps


ASSIST_SESSIONS, ASSIST_STEPS = _assist_v1(metadata)


def _elicitations_v1(md: sa.MetaData) -> sa.Table:
    """The elicited causal models as migration m007 creates them (frozen; :mod:`causalplan.experiments.elicitations`)."""
    return sa.Table(
        "elicitations",
        md,
        sa.Column("id", sa.Integer, primary_key=True, autoincrement=True),
        sa.Column("experiment_id", sa.String(200), sa.ForeignKey("experiments.id"), nullable=False),
        sa.Column("object", sa.String(200), nullable=False),
        sa.Column("task", sa.String(40), nullable=False),
        sa.Column("spec", sa.String(1000), nullable=False),  # the LLM spec of llm:SPEC (smollm2, scripted:FILE, ...)
        sa.Column("seed", sa.BigInteger, nullable=False),
        sa.Column("model", sa.String(1000), nullable=False),  # the causal model's id, llm:SPEC
        sa.Column("line", sa.Text, nullable=False),  # the model in the authors' line format (blank: empty)
        sa.Column("digest", sa.String(64), nullable=False),  # CausalModel.digest() of its attribute set
        sa.Column("prompts", sa.Text, nullable=False),  # JSON: the chat messages
        sa.Column("raw", sa.Text, nullable=False),  # JSON: the raw answer of each sample
        sa.Column("parsed", sa.Text, nullable=False),  # JSON: per sample status, ranked labels, hallucinated, invalid
        sa.Column("metrics", sa.Text, nullable=False),  # JSON: edge precision/recall/F1/Jaccard vs the reference
        sa.Column("settings", sa.Text, nullable=False),  # JSON: generation settings, reference model
        sa.Column("created_at", sa.String(40), nullable=False),
        sa.UniqueConstraint("experiment_id", "object", "task", "spec", "seed", name="uq_elicitation"),
    )


ELICITATIONS = _elicitations_v1(metadata)
#: The JSON columns of ``elicitations``.
ELICITATION_JSON_COLUMNS = ("prompts", "raw", "parsed", "metrics", "settings")

#: Columns that differ between two runs of the same config (timing and provenance).
VOLATILE_COLUMNS = ("id", "elapsed_s", "planner_s", "llm_s", "provenance", "created_at")
JSON_COLUMNS = ("trajectory", "planner_settings", "provenance", "initial_belief", "causal_model", "axes")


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


#: The keys of an LLM call's log in m003's format.
_M003_LLM_KEYS = (
    "raw", "parsed_action", "named", "status", "prompt_tokens", "completion_tokens", "cached_prompt_tokens",
    "latency_s", "cache_hit", "beta", "beta_source", "mean_token_probability", "response_format", "sample_index",
    "finish_reason",
)
_M003_POMCP_KEYS = {"value", "visits", "particles", "nodes", "random"}


def _m003_step(step: dict[str, Any]) -> dict[str, Any]:
    """One step's untyped decision log as a typed one (``type`` names it); the hybrid's two belief
    copies become its change: the case-2 update (``attribute: before → after``) and the filtered attribute."""
    info = step.get("info") or {}
    if "type" in info:
        return step
    attribute = step.get("attribute")
    llm = {k: v for k, v in (info.get("llm") or {}).items() if k in _M003_LLM_KEYS}
    final = info.get("final_action", step.get("action"))
    if "case" in info:
        updated = info.get("updated")
        before, after = info.get("belief_before") or {}, info.get("belief_after") or {}
        update = {"attribute": updated, "before": before[updated], "after": after[updated]} if updated else None
        new: dict[str, Any] = {"type": "hybrid", "llm": llm, "case": info["case"], "update": update,
                               "filtered": attribute, "final_action": final}
    elif "llm" in info:
        new = {"type": "llm", "llm": llm, "final_action": final}
    elif set(info) == {"belief"}:
        new = {"type": "greedy", "belief": info["belief"], "update": None, "filtered": attribute}
    elif info and set(info) <= _M003_POMCP_KEYS:
        new = {"type": "pomcp", **info}
    elif not info:
        new = {"type": "none"}
    else:
        new = {"type": "extra", "values": info}
    return {**step, "info": new}


def _m003_typed_records(conn: Connection) -> None:
    """Typed episode records: each step's decision log gets a ``type`` and stores the belief change
    instead of the belief before and after; new columns ``initial_belief`` (B_0, taken from the first
    hybrid step's old ``belief_before``; unknown, so null, for older greedy episodes) and
    ``causal_model`` (the experiment config's causal model)."""
    conn.execute(sa.text("ALTER TABLE episodes ADD COLUMN initial_belief TEXT"))
    conn.execute(sa.text("ALTER TABLE episodes ADD COLUMN causal_model TEXT"))
    models = {
        row[0]: json.loads(row[1]).get("causal_model")
        for row in conn.execute(sa.text("SELECT id, config FROM experiments"))
    }
    rows = conn.execute(sa.text("SELECT id, experiment_id, trajectory FROM episodes")).all()
    for episode_id, experiment_id, text in rows:
        steps = json.loads(text) or []
        first = (steps[0].get("info") or {}) if steps else {}
        prior = first.get("belief_before") if "case" in first else None
        model = models.get(experiment_id)
        conn.execute(
            sa.text("UPDATE episodes SET trajectory = :t, initial_belief = :b, causal_model = :m WHERE id = :i"),
            {
                "t": json.dumps([_m003_step(s) for s in steps], sort_keys=True),
                "b": json.dumps(prior, sort_keys=False),
                "m": json.dumps({"name": model, "source": ""} if isinstance(model, str) else None),
                "i": episode_id,
            },
        )


def _m004_episode_leases(conn: Connection) -> None:
    """Leases: the episodes a run is playing now (shared grids, see the module docstring)."""
    _leases_v1(sa.MetaData()).create(conn, checkfirst=True)


def _m005_assist_sessions(conn: Connection) -> None:
    """The assistant's sessions and their steps (``causalplan assist`` / ``serve``)."""
    for table in _assist_v1(sa.MetaData()):
        table.create(conn, checkfirst=True)


def _m006_episode_axes(conn: Connection) -> None:
    """Column ``axes``: the values of the grid axes an episode belongs to (JSON: the planner's base label,
    the causal model's id and digest, α, β, evolving or not, the position in its chain; null before)."""
    conn.execute(sa.text("ALTER TABLE episodes ADD COLUMN axes TEXT"))


def _m007_elicitations(conn: Connection) -> None:
    """Table ``elicitations``: the causal models an LLM wrote for a grid's ``llm:SPEC`` values, with prompts and answers."""
    md = sa.MetaData()
    _schema_v1(md)  # the table its foreign key names
    _elicitations_v1(md).create(conn, checkfirst=True)


MIGRATIONS: list[tuple[str, Callable[[Connection], None]]] = [
    ("m001_initial", _m001_initial),
    ("m002_episode_cell_index", _m002_episode_cell_index),
    ("m003_typed_records", _m003_typed_records),
    ("m004_episode_leases", _m004_episode_leases),
    ("m005_assist_sessions", _m005_assist_sessions),
    ("m006_episode_axes", _m006_episode_axes),
    ("m007_elicitations", _m007_elicitations),
]


def _now() -> str:
    return datetime.now(UTC).isoformat(timespec="milliseconds")


def store_url(store: str | Path) -> str:
    """A SQLAlchemy URL as is; a file path becomes ``sqlite:///ABSOLUTE_PATH`` (folders created)."""
    text = str(store)
    if "://" in text:
        return text
    try:
        path = Path(text).expanduser().resolve()
    except RuntimeError as exc:  # a symlink loop (Python 3.11 raises RuntimeError, later versions OSError)
        raise ConfigError(f"--store {text}: {exc}") from None
    path.parent.mkdir(parents=True, exist_ok=True)
    return f"sqlite:///{path}"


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


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:  # PermissionError: someone else's live process
        return True
    return True


@dataclass
class StoredExperiment:
    id: str
    config_hash: str
    config: dict[str, Any]
    created_at: str


class ReadOnlyStoreError(ConfigError):
    """The store opened but a write to it was refused (nothing was changed)."""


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
            sa.event.listen(self.engine, "begin", _sqlite_begin)
        if migrate:
            self.migrate()

    # ----- schema ---------------------------------------------------------------------
    def applied_migrations(self) -> list[str]:
        with self.engine.connect() as conn:
            if not sa.inspect(conn).has_table("migrations"):
                return []
            return [r[0] for r in conn.execute(sa.select(MIGRATIONS_TABLE.c.name))]

    @contextmanager
    def _write(self) -> Iterator[Connection]:
        """A write transaction that holds the database's write lock from its start (see the module
        docstring), so what it reads stays true until it commits. A store that can be read but not
        written (file mode, immutable file, read-only mount) fails with :class:`ReadOnlyStoreError`."""
        try:
            with self.engine.connect() as conn:
                conn.execution_options(causalplan_write=True)
                with conn.begin():
                    if self.engine.dialect.name == "postgresql":
                        conn.execute(sa.text("SELECT pg_advisory_xact_lock(7270231)"))
                    yield conn
        except OperationalError as exc:
            if "readonly" in str(exc.orig).lower() or "read-only" in str(exc.orig).lower():
                raise ReadOnlyStoreError(
                    f"the results store {redact(self.url)} cannot be written ({exc.orig}); "
                    "check its file's and folder's permissions, or give another --store"
                ) from None
            raise

    def migrate(self, upto: str | None = None) -> list[str]:
        """Apply the migrations not yet applied (each in its own transaction); return their names.

        Safe when several processes start on one store at once: each migration re-checks, under
        the write lock, that no other process applied it meanwhile."""
        done: list[str] = []
        try:
            with self._write() as conn:
                tables = set(sa.inspect(conn).get_table_names())
                if tables and MIGRATIONS_TABLE.name not in tables:  # another program's database: not adopted
                    raise ConfigError(
                        f"{redact(self.url)} is not a causalplan results store (it holds the tables "
                        f"{short_list(sorted(tables))} and no migrations table); give a new file or a results store"
                    )
                MIGRATIONS_TABLE.create(conn, checkfirst=True)
            for name, fn in MIGRATIONS:
                with self._write() as conn:
                    applied = {r[0] for r in conn.execute(sa.select(MIGRATIONS_TABLE.c.name))}
                    if name not in applied:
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
        """Record the experiment, or check that the stored one has the same config hash (under the
        write lock, so two runs starting at once agree on one row)."""
        try:
            return self._register(experiment)
        except IntegrityError:  # a database without a write lock at BEGIN: the other run won, compare
            return self._register(experiment)

    def _register(self, experiment: Experiment) -> StoredExperiment:
        with self._write() as conn:
            row = conn.execute(sa.select(EXPERIMENTS).where(EXPERIMENTS.c.id == experiment.name)).mappings().first()
            stored = None if row is None else StoredExperiment(
                row["id"], row["config_hash"], json.loads(row["config"]), row["created_at"]
            )
            if stored is None:
                created = _now()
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

    def add_episodes(
        self, experiment_id: str, config_hash: str, records: Iterable[dict[str, Any] | EpisodeRecord]
    ) -> int:
        """Insert finished episodes (store rows or records) in one transaction; episodes already stored are skipped."""
        rows = [self._row(experiment_id, config_hash, r.to_row() if isinstance(r, EpisodeRecord) else r) for r in records]
        if not rows:
            return 0
        try:
            with self._write() as conn:
                conn.execute(sa.insert(EPISODES), rows)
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
        return added

    # ----- leases ---------------------------------------------------------------------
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

    @staticmethod
    def _row(experiment_id: str, config_hash: str, record: dict[str, Any]) -> dict[str, Any]:
        row = {c.name: record.get(c.name) for c in EPISODES.columns if c.name not in ("id", "experiment_id")}
        for name in JSON_COLUMNS:
            value = record.get(name)
            if name in ("planner_settings", "provenance"):
                row[name] = _redacted_json(value)  # no credentials in the store (base_url with user:pass@...)
                continue
            row[name] = json.dumps(value, sort_keys=True)
        row.update(experiment_id=experiment_id, config_hash=config_hash, created_at=_now())
        return row

    def episodes(
        self, experiment_id: str | None = None, *, with_trajectory: bool = True, keys: Iterable[str] | None = None
    ) -> list[dict[str, Any]]:
        """Stored episodes (JSON columns decoded), ordered by episode key; optionally only ``keys``.
        ``with_trajectory=False`` leaves out the steps and the initial belief (the summary columns only)."""
        cols = [c for c in EPISODES.columns if with_trajectory or c.name not in ("trajectory", "initial_belief")]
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
                    row[name] = None if row[name] is None else json.loads(row[name])  # NULL: a column added later (axes)
        return rows

    def records(
        self, experiment_id: str | None = None, *, with_trajectory: bool = True, keys: Iterable[str] | None = None
    ) -> list[EpisodeRecord]:
        """Stored episodes as typed records (without the trajectory, ``steps`` is empty; the totals hold)."""
        return [EpisodeRecord.from_row(r) for r in self.episodes(experiment_id, with_trajectory=with_trajectory, keys=keys)]

    # ----- elicitations ---------------------------------------------------------------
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
        with self.engine.connect() as conn:
            row = conn.execute(q).mappings().first()
        return None if row is None else self._elicitation_row(row)

    def add_elicitation(self, row: dict[str, Any]) -> dict[str, Any]:
        """Store an elicitation (the table's columns; JSON ones as values) unless one is stored for the same
        experiment, object, task, spec and seed; return the stored one — this, or the one another run wrote
        first (under the write lock, so two runs starting at once plan with the same model)."""
        values: dict[str, Any] = {c.name: row.get(c.name) for c in ELICITATIONS.columns if c.name not in ("id", "created_at")}
        for name in ELICITATION_JSON_COLUMNS:
            values[name] = json.dumps(values[name], sort_keys=True, ensure_ascii=False)
        values["created_at"] = _now()
        where = self._elicitation_where(values["experiment_id"], values["object"], values["task"], values["spec"],
                                        values["seed"])
        try:
            with self._write() as conn:
                if conn.execute(sa.select(ELICITATIONS.c.id).where(where)).first() is None:
                    conn.execute(sa.insert(ELICITATIONS).values(**values))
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
        with self.engine.connect() as conn:
            if not sa.inspect(conn).has_table("elicitations"):  # a store not migrated yet
                return []
            return [self._elicitation_row(r) for r in conn.execute(q).mappings()]

    def close(self) -> None:
        self.engine.dispose()

    def __enter__(self) -> Store:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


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


def _stale(lease: Any, now: float, stale_after_s: float, owner: LeaseOwner) -> bool:
    """A lease whose heartbeat is too old, or whose owner's pid is gone from this host."""
    if now - float(lease.heartbeat_at) > stale_after_s:
        return True
    return bool(lease.host == owner.host and not _pid_alive(int(lease.pid)))


def _sqlite_pragmas(dbapi_conn: Any, _record: Any) -> None:
    cur = dbapi_conn.cursor()
    cur.execute("PRAGMA busy_timeout=30000")  # first: switching to WAL needs a lock another starter may hold
    tables = {r[0] for r in cur.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}
    # another program's database is left as it is (Store.migrate refuses it); a new file or a store goes to WAL.
    # SQLite may answer SQLITE_BUSY to the journal-mode switch without calling the busy handler when
    # another process is switching the same fresh file at the same moment: retry it for a while.
    for attempt in range(100 if not tables or MIGRATIONS_TABLE.name in tables else 0):
        try:
            cur.execute("PRAGMA journal_mode=WAL")
            break
        except sqlite3.OperationalError as exc:
            if "locked" not in str(exc) or attempt == 99:
                raise
            time.sleep(0.05 + 0.01 * attempt)
    cur.execute("PRAGMA synchronous=NORMAL")
    cur.execute("PRAGMA foreign_keys=ON")
    cur.close()
    # SQLAlchemy, not the sqlite3 module, begins transactions (_sqlite_begin), so they can be IMMEDIATE
    dbapi_conn.isolation_level = None


def _sqlite_begin(conn: Connection) -> None:
    """Write transactions (:meth:`Store._write`) take the write lock at BEGIN; reads stay deferred."""
    conn.exec_driver_sql("BEGIN IMMEDIATE" if conn.get_execution_options().get("causalplan_write") else "BEGIN")
