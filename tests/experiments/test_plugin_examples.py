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
