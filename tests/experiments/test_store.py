"""The store: named append-only migrations, one row per episode, transactional and idempotent writes.

Each test runs against SQLite and PostgreSQL (the ``store_url`` fixture)."""

from __future__ import annotations

from pathlib import Path

import sqlalchemy as sa
from experiment_helpers import snapshot, write_config

from causalplan.experiments import MIGRATIONS, Store, load_config, run_experiment
from causalplan.experiments.store import store_url as to_url


def test_migrations_are_named_recorded_and_applied_once(store_url: str) -> None:
    path = store_url
    st = Store(path, migrate=False)
    assert st.migrate(upto="m001_initial") == ["m001_initial"]
    assert st.applied_migrations() == ["m001_initial"]
    assert st.migrate() == [name for name, _ in MIGRATIONS[1:]]
    assert st.migrate() == []
    assert Store(path).applied_migrations() == [name for name, _ in MIGRATIONS]
    indexes = {ix["name"] for ix in sa.inspect(st.engine).get_indexes("episodes")}
    assert "ix_episodes_cell" in indexes
    tables = set(sa.inspect(st.engine).get_table_names())
    assert {"migrations", "experiments", "episodes", "episode_leases", "assist_sessions", "elicitations"} <= tables


def test_rows_hold_the_episode_and_its_provenance(tmp_path: Path, store_url: str) -> None:
    exp = load_config(write_config(tmp_path / "c.yaml", runs=1, objects=["wall_lamp"]))
    url = to_url(store_url)
    assert url.startswith(("sqlite:///", "postgresql+psycopg://"))
    summary = run_experiment(exp, url, workers=1, progress=False)  # a SQLAlchemy URL works too
    assert summary.played == summary.total == (1 + 3) * 4
    st = Store(url)
    rows = st.episodes("t")
    row = next(r for r in rows if r["episode_key"] == "wall_lamp/troubleshooting/Cord/0/oracle")
    assert row["steps"] == 1 and row["terminal"] and row["reward_pct"] == 100.0
    assert row["reward"] == row["max_reward"] == 10 and row["basu_reward"] == 9
    assert row["trajectory"][0]["action"].startswith("Replace") and "info" in row["trajectory"][0]
    assert row["config_hash"] == exp.config_hash and row["seed"] > 0
    assert {"causalplan", "python", "numpy", "llama_cpp_python", "git_commit", "source_sha256"} <= set(row["provenance"])
    greedy = next(r for r in rows if r["planner_label"] == "greedy+hcm")
    assert greedy["planner_settings"] == {"alpha": 0.9, "prior": "hcm", "tie_break": "random"}
    stored = st.experiment("t")
    assert stored is not None and stored.config["planners"][0]["label"] == "greedy+hcm"


def test_writes_skip_episodes_already_stored(tmp_path: Path, store_url: str) -> None:
    exp = load_config(write_config(tmp_path / "c.yaml", runs=1, objects=["wall_lamp"]))
    path = store_url
    run_experiment(exp, path, workers=1, progress=False)
    st = Store(path)
    rows = st.episodes("t")
    before = snapshot(path)
    assert st.add_episodes("t", exp.config_hash, rows[:3]) == 0
    assert snapshot(path) == before
    again = run_experiment(exp, path, workers=1, progress=False)
    assert again.played == 0 and again.skipped == len(rows)
