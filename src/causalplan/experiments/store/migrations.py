"""The store's schema migrations: named, append-only functions (:data:`MIGRATIONS`); never edit one
that has shipped, add the next instead. :meth:`causalplan.experiments.store.Store.migrate` applies them."""

from __future__ import annotations

import json
from collections.abc import Callable
from typing import Any

import sqlalchemy as sa
from sqlalchemy.engine import Connection

from causalplan.experiments.store.schema import assist_v1, elicitations_v1, failures_v1, leases_v1, schema_v1, spend_v1


def _m001_initial(conn: Connection) -> None:
    """experiments and episodes tables."""
    experiments, episodes = schema_v1(sa.MetaData())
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
    leases_v1(sa.MetaData()).create(conn, checkfirst=True)


def _m005_assist_sessions(conn: Connection) -> None:
    """The assistant's sessions and their steps (``causalplan assist`` / ``serve``)."""
    for table in assist_v1(sa.MetaData()):
        table.create(conn, checkfirst=True)


def _m006_episode_axes(conn: Connection) -> None:
    """Column ``axes``: the values of the grid axes an episode belongs to (JSON: the planner's base label,
    the causal model's id and digest, α, β, evolving or not, the position in its chain; null before)."""
    conn.execute(sa.text("ALTER TABLE episodes ADD COLUMN axes TEXT"))


def _m007_elicitations(conn: Connection) -> None:
    """Table ``elicitations``: the causal models an LLM wrote for a grid's ``llm:SPEC`` values, with prompts and answers."""
    md = sa.MetaData()
    schema_v1(md)  # the table its foreign key names
    elicitations_v1(md).create(conn, checkfirst=True)


def _m008_episode_failures(conn: Connection) -> None:
    """Table ``episode_failures``: episodes whose worker or node died on every try (not results)."""
    failures_v1(sa.MetaData()).create(conn, checkfirst=True)


def _m009_llm_spend(conn: Connection) -> None:
    """Tables ``llm_spend`` (the LLM requests an experiment's runs paid for) and ``llm_plans`` (the plans they
    started from): what a budget counts, and what ``status`` and the report show as spent."""
    for table in spend_v1(sa.MetaData()):
        table.create(conn, checkfirst=True)


def _m010_episode_time_index(conn: Connection) -> None:
    """An index of the episodes by experiment and the time they were stored: ``status`` reads the episodes of its
    rate window (and the first one) without scanning the experiment's rows."""
    conn.execute(sa.text("CREATE INDEX IF NOT EXISTS ix_episodes_stored_at ON episodes (experiment_id, created_at)"))


MIGRATIONS: list[tuple[str, Callable[[Connection], None]]] = [
    ("m001_initial", _m001_initial),
    ("m002_episode_cell_index", _m002_episode_cell_index),
    ("m003_typed_records", _m003_typed_records),
    ("m004_episode_leases", _m004_episode_leases),
    ("m005_assist_sessions", _m005_assist_sessions),
    ("m006_episode_axes", _m006_episode_axes),
    ("m007_elicitations", _m007_elicitations),
    ("m008_episode_failures", _m008_episode_failures),  # read and written by causalplan.experiments.store.failures
    ("m009_llm_spend", _m009_llm_spend),  # read and written by causalplan.experiments.store.spend
    ("m010_episode_time_index", _m010_episode_time_index),  # read by causalplan.experiments.store.progress
]

