"""The example plugins (examples/plugins/, docs/plugins.md), installed as pip would (a dist-info on sys.path):
listed with their options and distributions, a 2-worker grid with both, and the response cache keyed by
the backend's declared options (a changed ``confidence`` misses it)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
from experiment_helpers import write_config
from typer.testing import CliRunner

from causalplan.cli import app
from causalplan.experiments import Store, load_config, run_experiment
from causalplan.llm.backends.registry import BACKENDS
from causalplan.planners.record import EpisodeRecord, HybridLog
from causalplan.planners.registry import REGISTRY
from plugin_site import EXAMPLES, install_example

TABLE = EXAMPLES / "causalplan-table" / "answers.csv"
THOMPSON = {"name": "causalplan-thompson", "version": "0.1.0"}
TABLE_DIST = {"name": "causalplan-table", "version": "0.1.0"}


@pytest.fixture
def examples(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    site = tmp_path / "site"
    for example in ("causalplan-thompson", "causalplan-table"):
        monkeypatch.syspath_prepend(str(install_example(site, example)))
    monkeypatch.syspath_prepend(str(site))  # spawned worker processes inherit sys.path
    REGISTRY.rescan()
    BACKENDS.rescan()


def _records(store: Path) -> list[EpisodeRecord]:
    st = Store(store)
    try:
        return [EpisodeRecord.from_row(r) for r in st.episodes("t")]
    finally:
        st.close()


def _llm_calls(records: list[EpisodeRecord]) -> list[Any]:
    return [s.info.llm for r in records for s in r.steps if isinstance(s.info, HybridLog)]


def _grid(tmp_path: Path, name: str, confidence: float, planners: list[dict[str, Any]] | None = None) -> Path:
    hybrid = {"name": "llm+hcm", "options": {"llm": f"table:{TABLE}", "beta": "logprobs", "confidence": confidence,
                                             "cache_path": str(tmp_path / "cache.sqlite")}}
    return write_config(tmp_path / f"{name}.yaml", planners=[*(planners or []), hybrid], objects=["wall_lamp"],
                        tasks=["troubleshooting"], runs=1)


def test_the_examples_are_listed_with_their_options_and_distributions(examples: None) -> None:
    out = CliRunner().invoke(app, ["planners", "thompson"])
    assert out.exit_code == 0, out.output
    assert "thompson — Thompson sampling" in out.output and "from causalplan-thompson 0.1.0" in out.output
    assert "weight" in out.output and "a number > 0" in out.output
    out = CliRunner().invoke(app, ["backends", "table"])
    assert out.exit_code == 0, out.output
    assert "--llm table:FILE" in out.output and "from causalplan-table 0.1.0" in out.output
    assert "confidence" in out.output and "warning" not in out.output
    bad = CliRunner().invoke(app, ["run", "--object", "wall_lamp", "--task", "troubleshooting", "--planner", "thompson",
                                   "-o", "weight=0"])
    assert bad.exit_code == 2 and "planner thompson: option weight=0: must be a number > 0" in bad.output, bad.output


def test_a_two_worker_grid_plays_both_and_a_changed_backend_option_misses_the_cache(tmp_path: Path,
                                                                                     examples: None) -> None:
    config = _grid(tmp_path, "a", 0.8, planners=[{"name": "thompson", "options": {"weight": 4.0}}])
    summary = run_experiment(load_config(config), tmp_path / "a.sqlite", workers=2, progress=False)
    assert summary.played == summary.total == 2 * 3  # two planners, the wall lamp's three faults
    records = _records(tmp_path / "a.sqlite")
    assert sorted({r.planner for r in records}) == ["llm+hcm", "thompson"]
    for r in records:
        assert r.provenance is not None
        assert r.provenance["plugins"] == [THOMPSON if r.planner == "thompson" else TABLE_DIST]
    hybrid = next(r for r in records if r.planner == "llm+hcm")
    assert hybrid.planner_settings["backend"] == "table"
    assert hybrid.planner_settings["backend_options"] == {"file": str(TABLE), "confidence": 0.8}
    assert "base_url" not in hybrid.planner_settings and "reasoning_effort" not in hybrid.planner_settings
    assert next(r for r in records if r.planner == "thompson").planner_settings == {"alpha": 0.9, "weight": 4.0,
                                                                                    "prior": "hcm"}
    first = _llm_calls(records)
    assert first and [c.beta for c in first] == pytest.approx([0.8] * len(first)) and not any(c.cache_hit for c in first)

    # the same grid with another confidence: nothing comes from the cache, β is the new one
    run_experiment(load_config(_grid(tmp_path, "b", 0.3)), tmp_path / "b.sqlite", workers=1, progress=False)
    second = _llm_calls(_records(tmp_path / "b.sqlite"))
    assert len(second) == len(first) and not any(c.cache_hit for c in second)
    assert [c.beta for c in second] == pytest.approx([0.3] * len(second))
    # and the first confidence again: every answer from the cache
    run_experiment(load_config(_grid(tmp_path, "c", 0.8)), tmp_path / "c.sqlite", workers=1, progress=False)
    third = _llm_calls(_records(tmp_path / "c.sqlite"))
    assert third and all(c.cache_hit for c in third) and [c.beta for c in third] == pytest.approx([0.8] * len(third))


def test_a_study_resumed_after_its_backend_plugin_was_upgraded_asks_again_and_the_report_says_so(
        tmp_path: Path, examples: None) -> None:
    import shutil
    import sqlite3

    from causalplan.experiments import episode
    from causalplan.report import build_report
    from plugin_site import add_dist

    store = tmp_path / "u.sqlite"
    config = load_config(_grid(tmp_path, "u", 0.8))
    run_experiment(config, store, workers=1, progress=False)
    with sqlite3.connect(store) as con:  # as if the run had stopped after its first episode
        kept = con.execute("SELECT min(episode_key) FROM episodes").fetchone()[0]
        con.execute("DELETE FROM episodes WHERE episode_key != ?", (kept,))
    con.close()
    site = tmp_path / "site"
    shutil.rmtree(site / "causalplan_table-0.1.0.dist-info")  # pip install -U causalplan-table
    add_dist(site, "causalplan-table", "0.2.0", {"causalplan.llm_backends": {"table": "causalplan_table:BACKEND"}})
    BACKENDS.rescan()
    episode._PLANNERS.clear()  # a resumed run is a new process: nothing built by the first run is left
    summary = run_experiment(config, store, workers=1, progress=False)
    assert summary.played == 2
    records = _records(store)
    versions = {r.episode_key: r.provenance["plugins"][0]["version"] for r in records if r.provenance}
    assert sorted(versions.values()) == ["0.1.0", "0.2.0", "0.2.0"] and versions[kept] == "0.1.0"
    upgraded = [r for r in records if r.episode_key != kept]
    assert not any(c.cache_hit for c in _llm_calls(upgraded))  # 0.1.0's answers are not served to 0.2.0
    page = build_report(store, tmp_path / "report").html.read_text(encoding="utf-8")
    assert "the episodes used several versions of a plugin (causalplan-table 0.1.0, 0.2.0)" in page
