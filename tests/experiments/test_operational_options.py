"""Options that say how the work is done (retries, budgets, the cache: declared ``operational``) are not in
the config hash: a run stopped by its budget resumes on its store with a larger one. A store written when
they were hashed still resumes; an option that changes results still needs a new store."""

from __future__ import annotations

import sqlite3
from pathlib import Path

import pytest
from experiment_helpers import write_config

from causalplan.errors import ConfigError
from causalplan.experiments import Store, load_config, run_experiment
from causalplan.planners.registry import planner_info

pytest.importorskip("openai")


def _config(tmp_path: Path, **llm_options: object) -> Path:
    options = {"llm": "openai:m", "base_url": "http://127.0.0.1:9/v1", "cache": False, **llm_options}
    return write_config(tmp_path / "c.yaml", objects=["wall_lamp"], tasks=["assembly"],
                        planners=[{"name": "greedy"}, {"name": "llm", "options": options}], runs=1)


def test_the_declarations():
    info = planner_info("llm")
    options = {"llm": "openai:m", "retries": 2, "step_timeout_s": 9, "cache": False, "timeout_s": 3, "temperature": 0}
    assert info.operational(options) == {"retries", "step_timeout_s", "cache", "timeout_s"}
    assert planner_info("greedy").operational({"alpha": 0.9}) == set()


def test_a_larger_budget_resumes_the_same_store(tmp_path: Path):
    first = load_config(_config(tmp_path, retries=2, step_timeout_s=8))
    again = load_config(_config(tmp_path, retries=5, step_timeout_s=100, timeout_s=30, cache=True))
    assert first.config_hash == again.config_hash and first.legacy_config_hash != again.legacy_config_hash
    store = tmp_path / "s.sqlite"
    Store(store).register(first)
    Store(store).register(again)  # accepted: the same episodes
    stored = Store(store).experiments()[0]
    assert stored.config["planners"][1]["options"]["retries"] == 2  # what the first run used is kept
    changed = load_config(_config(tmp_path, retries=2, step_timeout_s=8, temperature=0.0))
    with pytest.raises(ConfigError, match="config hash"):
        Store(store).register(changed)


def test_a_store_hashed_with_the_operational_options_still_resumes(tmp_path: Path):
    exp = load_config(_config(tmp_path, retries=2))
    store = tmp_path / "s.sqlite"
    run_experiment(load_config(write_config(tmp_path / "g.yaml", objects=["wall_lamp"], tasks=["assembly"],
                                            planners=[{"name": "greedy"}], runs=1, name="other")), store,
                   workers=1, progress=False)
    Store(store).register(exp)
    with sqlite3.connect(store) as conn:  # as the code before this change hashed it
        conn.execute("UPDATE experiments SET config_hash = ? WHERE id = ?", (exp.legacy_config_hash, exp.name))
    with pytest.raises(ConfigError, match="config hash"):  # the legacy hash names retries=2: 3 is another config
        Store(store).register(load_config(_config(tmp_path, retries=3)))
    Store(store).register(load_config(_config(tmp_path, retries=2)))  # accepted, and the stored hash brought up to date
    upgraded = Store(store).experiments()[1]
    assert upgraded.config_hash == upgraded.config["config_hash"] == exp.config_hash
    Store(store).register(load_config(_config(tmp_path, retries=3)))  # now a larger budget resumes too
