"""Large stores: the index of episodes by time (migration m010) applied to an older store, the resumed run's skip
that never builds the specs of stored episodes, the shared decoding of repeated JSON, and the bulk writer of
``benchmarks/million.py`` whose rows ``status``, the report and a resumed run read. SQLite and PostgreSQL."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path
from typing import Any

import pytest
import sqlalchemy as sa
from experiment_helpers import snapshot, write_config

from causalplan.experiments import Store, expand, load_config, run_experiment
from causalplan.experiments.grid import iter_specs, pending
from causalplan.experiments.store import JSON_COLUMNS

ROOT = Path(__file__).resolve().parents[2]


def _benchmark(name: str) -> Any:
    spec = importlib.util.spec_from_file_location(name, ROOT / "benchmarks" / f"{name}.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_time_index_is_added_to_an_older_store_without_losing_rows(tmp_path: Path, store_url: str) -> None:
    config = write_config(tmp_path / "c.yaml", runs=1)
    old = Store(store_url, migrate=False)
    old.migrate(upto="m009_llm_spend")  # the store as the version before this migration left it
    assert "m010_episode_time_index" not in old.applied_migrations()
    old.close()
    run_experiment(load_config(config), Store(store_url, migrate=False), workers=1, progress=False)
    before = snapshot(store_url)
    assert len(before) > 10
    with Store(store_url) as st:  # opening migrates
        assert st.applied_migrations()[-1] == "m010_episode_time_index"
        indexes = {ix["name"]: ix["column_names"] for ix in sa.inspect(st.engine).get_indexes("episodes")}
    assert indexes["ix_episodes_stored_at"] == ["experiment_id", "created_at"]
    assert snapshot(store_url) == before


def test_the_status_window_query_uses_the_time_index(tmp_path: Path) -> None:
    path = tmp_path / "s.sqlite"
    with Store(path) as st, st.engine.connect() as conn:
        plan = " ".join(str(r[-1]) for r in conn.exec_driver_sql(
            "EXPLAIN QUERY PLAN SELECT created_at FROM episodes WHERE experiment_id = 'x' AND created_at >= '2026' "
            "ORDER BY created_at"))
    assert "ix_episodes_stored_at" in plan, plan


def test_pending_gives_what_expand_minus_the_stored_gives(tmp_path: Path) -> None:
    # several causal models, troubleshooting faults, planners with and without the HCM: the same order and specs
    (tmp_path / "models.txt").write_text("Lightbulb,Cord\nLightbulb,Lamp_body|Cord,Lamp_body\n", encoding="utf-8")
    config = load_config(write_config(tmp_path / "c.yaml", runs=3, causal_model=["expert", "models.txt:2"],
                                      objects=["wall_lamp"], tasks=["assembly"]))
    assert config.multi_model
    specs = expand(config)
    many = load_config(write_config(tmp_path / "d.yaml", runs=2))  # troubleshooting: every fault
    assert pending(many, set()) == (len(expand(many)), expand(many))
    assert list(iter_specs(config)) == specs
    finished = {s.key for s in specs[::3]} | {"not/a/key"}
    total, todo = pending(config, finished)
    assert total == len(specs)
    assert todo == [s for s in specs if s.key not in finished]
    assert [(s.seed, s.axes) for s in todo] == [(s.seed, s.axes) for s in specs if s.key not in finished]


def test_shared_json_decoding_gives_the_stored_values(tmp_path: Path) -> None:
    path = tmp_path / "s.sqlite"
    run_experiment(load_config(write_config(tmp_path / "c.yaml", runs=2)), path, workers=1, progress=False)
    with Store(path) as st, st.engine.connect() as conn:
        raw = {r["episode_key"]: r for r in conn.execute(sa.text("SELECT * FROM episodes")).mappings()}
        rows = st.episodes()
    assert len(rows) == len(raw) > 10
    for row in rows:
        for name in JSON_COLUMNS:
            text = raw[row["episode_key"]][name]
            assert row[name] == (None if text is None else json.loads(text)), name
    assert rows[0]["provenance"] is rows[1]["provenance"]  # decoded once, shared


def test_the_bulk_writer_makes_a_store_status_report_and_a_resumed_run_read(
        tmp_path: Path, store_url: str, capsys: pytest.CaptureFixture[str]) -> None:
    million = _benchmark("million")
    folder = tmp_path / "m"
    assert million.main(["--episodes", "300", "--leave", "20", "--templates", "8", "--batch", "64",
                         "--store", store_url, "--dir", str(folder), "--no-measure"]) == 0
    out = capsys.readouterr().out
    config = folder / "million.yaml"
    assert f"config: {config}" in out
    from causalplan.cli.status_cmd import status_text

    with Store(store_url) as st:
        assert "280 of 300 episodes; partial" in status_text(st, "million")
        rows = st.episodes("million", with_trajectory=True)
    keys = [s.key for s in expand(load_config(config))]
    assert sorted(r["episode_key"] for r in rows) == sorted(keys[:280])
    seeds = {s.key: s.seed for s in expand(load_config(config))}
    assert all(r["seed"] == seeds[r["episode_key"]] for r in rows)
    from causalplan.report import build_report

    result = build_report(store_url, tmp_path / "report", experiment="million")
    assert [(c["planner"], c["episodes"]) for c in result.cells] == [("random", 280)]
    resumed = run_experiment(load_config(config), store_url, workers=1, progress=False)
    assert (resumed.skipped, resumed.played, resumed.total) == (280, 20, 300)


def test_the_paired_bulk_store_copies_each_planner_from_its_own_templates(tmp_path: Path, store_url: str) -> None:
    """``--paired``: two planners, half the grid each; every copied row is of its key's planner, and the report pairs
    them all (its headline comparison over every run but the --leave last)."""
    million = _benchmark("million")
    folder = tmp_path / "p"
    assert million.main(["--episodes", "40", "--leave", "3", "--templates", "4", "--batch", "16", "--paired",
                         "--store", store_url, "--dir", str(folder), "--no-measure"]) == 0
    with Store(store_url) as st:
        rows = st.episodes("million", with_trajectory=False)
    assert len(rows) == 34 and all(r["episode_key"].endswith("/" + r["planner_label"]) for r in rows)
    from causalplan.report import build_report

    result = build_report(store_url, tmp_path / "report", experiment="million")
    assert [(c["treatment"], c["baseline"], c["pairs"]) for c in result.comparisons] == [("greedy+hcm", "greedy", 17)]
    assert million.main(["--episodes", "41", "--paired", "--no-measure", "--dir", str(folder)]) == 2
