"""The results store's tables, as the migrations leave them (:mod:`.migrations` creates them).

Each ``NAME_vK`` function builds a table as one migration created it and is frozen once shipped;
the module-level tables are the current schema, for queries (columns later migrations add are
appended here).
"""

from __future__ import annotations

from typing import Any

import sqlalchemy as sa

metadata = sa.MetaData()

MIGRATIONS_TABLE = sa.Table(
    "migrations",
    metadata,
    sa.Column("name", sa.String(200), primary_key=True),
    sa.Column("applied_at", sa.String(40), nullable=False),
)

def schema_v1(md: sa.MetaData) -> tuple[sa.Table, sa.Table]:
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
EXPERIMENTS, EPISODES = schema_v1(metadata)
EPISODES.append_column(sa.Column("initial_belief", sa.Text))  # m003: B_0 of a factored-belief planner (JSON)
EPISODES.append_column(sa.Column("causal_model", sa.Text))  # m003: the causal model's name and source (JSON)
EPISODES.append_column(sa.Column("axes", sa.Text))  # m006: the episode's grid-axis values (JSON; causalplan.experiments.axes)

def leases_v1(md: sa.MetaData) -> sa.Table:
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


LEASES = leases_v1(metadata)


def assist_v1(md: sa.MetaData) -> tuple[sa.Table, sa.Table]:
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


ASSIST_SESSIONS, ASSIST_STEPS = assist_v1(metadata)


def elicitations_v1(md: sa.MetaData) -> sa.Table:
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


ELICITATIONS = elicitations_v1(metadata)
def failures_v1(md: sa.MetaData) -> sa.Table:
    """The table as migration m008 creates it (frozen)."""
    return sa.Table(
        "episode_failures",
        md,
        sa.Column("experiment_id", sa.String(200), primary_key=True),
        sa.Column("episode_key", sa.String(500), primary_key=True),
        sa.Column("error", sa.Text, nullable=False),
        sa.Column("host", sa.String(255), nullable=False),
        sa.Column("pid", sa.Integer, nullable=False),
        sa.Column("failed_at", sa.String(40), nullable=False),
    )


FAILURES = failures_v1(metadata)


def spend_v1(md: sa.MetaData) -> tuple[sa.Table, sa.Table]:
    """The tables as migration m009 creates them (frozen; :mod:`causalplan.experiments.store.spend`): every LLM
    request an experiment's runs paid for (answered requests that were sent, not cache hits), and the plans
    (``causalplan experiment plan``) its runs started from."""
    spend = sa.Table(
        "llm_spend",
        md,
        sa.Column("id", sa.Integer, primary_key=True, autoincrement=True),
        sa.Column("experiment_id", sa.String(200), nullable=False, index=True),
        sa.Column("key", sa.String(64), nullable=False),  # the response-cache key of the request
        sa.Column("backend", sa.String(100), nullable=False),
        sa.Column("model", sa.String(200), nullable=False),  # as requested
        sa.Column("server_model", sa.String(200)),  # as the server said it answered
        sa.Column("prompt_tokens", sa.Integer, nullable=False),
        sa.Column("cached_prompt_tokens", sa.Integer, nullable=False),
        sa.Column("completion_tokens", sa.Integer, nullable=False),
        sa.Column("reasoning_tokens", sa.Integer, nullable=False),
        sa.Column("cost_usd", sa.Float),  # null: no price known for the model
        sa.Column("estimated", sa.Boolean, nullable=False),  # the server reported no usable token counts
        sa.Column("host", sa.String(255), nullable=False),
        sa.Column("pid", sa.Integer, nullable=False),
        sa.Column("at", sa.Float, nullable=False),  # seconds since the epoch, the paying host's clock
    )
    plans = sa.Table(
        "llm_plans",
        md,
        sa.Column("id", sa.Integer, primary_key=True, autoincrement=True),
        sa.Column("experiment_id", sa.String(200), nullable=False, index=True),
        sa.Column("config_hash", sa.String(64), nullable=False),
        sa.Column("plan", sa.Text, nullable=False),  # JSON: what `experiment plan --json` prints
        sa.Column("created_at", sa.String(40), nullable=False),
    )
    return spend, plans


SPEND, PLANS = spend_v1(metadata)

#: The JSON columns of ``elicitations``.
ELICITATION_JSON_COLUMNS = ("prompts", "raw", "parsed", "metrics", "settings")

#: Columns that differ between two runs of the same config (timing and provenance).
VOLATILE_COLUMNS = ("id", "elapsed_s", "planner_s", "llm_s", "provenance", "created_at")
#: Entries of an LLM call's log that depend on timing or on what the worker ran before (KV cache).
VOLATILE_LLM_KEYS = ("latency_s", "cache_hit", "cached_prompt_tokens", "cost_usd", "attempts", "rate_limited")


def comparable(row: dict[str, Any]) -> dict[str, Any]:
    """An episode row without what differs between two runs of the same config (:data:`VOLATILE_COLUMNS`,
    and :data:`VOLATILE_LLM_KEYS` wherever they stand in its JSON): two runs' rows are equal if they played alike."""

    def scrub(value: Any) -> Any:
        if isinstance(value, dict):
            return {k: scrub(v) for k, v in value.items() if k not in VOLATILE_LLM_KEYS}
        if isinstance(value, list):
            return [scrub(v) for v in value]
        return value

    return {k: scrub(v) for k, v in row.items() if k not in VOLATILE_COLUMNS}
JSON_COLUMNS = ("trajectory", "planner_settings", "provenance", "initial_belief", "causal_model", "axes")

