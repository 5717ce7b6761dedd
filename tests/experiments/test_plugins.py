"""Planners from plugins (entry points) and from register_planner work in worker processes too."""

from __future__ import annotations

from pathlib import Path

import pytest
from experiment_helpers import write_config

from causalplan.experiments import Store, load_config, run_experiment
from causalplan.planners import registry
from causalplan.planners.options import NoOptions

PLUGIN = '''
from causalplan.planners.options import NoOptions
from causalplan.planners.random_planner import RandomPlanner
from causalplan.planners.registry import PlannerInfo


def demo_planner(**options):
    return RandomPlanner(name="demo")


PLANNER = PlannerInfo("demo", "cp_demo_plugin:demo_planner", NoOptions, "Random play from a plugin.")
'''


@pytest.fixture
def clean_registry() -> None:
    """The entry points are read again (registrations made by a test do not outlive it: tests/conftest.py)."""
    from causalplan.llm.backends.registry import BACKENDS

    registry.REGISTRY.rescan()
    BACKENDS.rescan()


def _played(store: Path) -> dict[str, int]:
    counts: dict[str, int] = {}
    for row in Store(store).episodes("t"):
        counts[row["planner"]] = counts.get(row["planner"], 0) + 1
    return counts


def test_an_entry_point_planner_runs_in_worker_processes(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                         clean_registry: None) -> None:
    site = tmp_path / "site"
    (site / "cp_demo_plugin").mkdir(parents=True)
    (site / "cp_demo_plugin" / "__init__.py").write_text(PLUGIN, encoding="utf-8")
    dist = site / "cp_demo_plugin-0.1.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: cp-demo-plugin\nVersion: 0.1\n", encoding="utf-8")
    (dist / "entry_points.txt").write_text("[causalplan.planners]\ndemo = cp_demo_plugin:PLANNER\n", encoding="utf-8")
    monkeypatch.syspath_prepend(str(site))  # spawned workers inherit sys.path

    assert registry.planner_info("demo").description == "Random play from a plugin."
    config = write_config(tmp_path / "p.yaml", planners=[{"name": "demo"}, {"name": "greedy"}], runs=1)
    summary = run_experiment(load_config(config), tmp_path / "p.sqlite", workers=2, progress=False)
    n = 2 + 3 + 6  # per planner: assembly of both objects, then every fault of the wall lamp and the flashlight
    assert summary.played == summary.total == 2 * n
    assert _played(tmp_path / "p.sqlite") == {"demo": n, "greedy": n}


def test_register_planner_at_run_time_works_with_two_workers(tmp_path: Path, clean_registry: None) -> None:
    registry.register_planner("mine", "plugin_helpers:MinePlanner", options=__import__("plugin_helpers").MineOptions)
    config = write_config(tmp_path / "m.yaml", planners=[{"name": "mine", "options": {"label": "x"}}], runs=1)
    exp = load_config(config)
    assert exp.planners[0].options == {"label": "x"}
    summary = run_experiment(exp, tmp_path / "m.sqlite", workers=2, progress=False)
    assert summary.played == summary.total == 11
    assert _played(tmp_path / "m.sqlite") == {"mine": 11}


def test_a_bad_plugin_option_fails_before_any_episode(tmp_path: Path, clean_registry: None) -> None:
    from causalplan.errors import ConfigError

    registry.register_planner("quiet", "causalplan.planners.random_planner:RandomPlanner", options=NoOptions)
    config = write_config(tmp_path / "q.yaml", planners=[{"name": "quiet", "options": {"alpha": 0.9}}])
    with pytest.raises(ConfigError, match=r"planners\[0\] \(quiet\)\.options: planner quiet: unknown option alpha=0\.9"):
        load_config(config)


def test_register_backend_at_run_time_works_with_two_workers(tmp_path: Path, clean_registry: None) -> None:
    import plugin_helpers

    from causalplan.llm.backends.registry import BackendInfo, SpecForm, register_backend

    register_backend(BackendInfo("echo", "Always the same answer.", (SpecForm("echo:WORD", r"echo:(?P<word>.+)"),),
                                 plugin_helpers.EchoOptions, "plugin_helpers:EchoBackend"))
    planners = [{"name": "llm+hcm", "options": {"llm": "echo:nonsense", "cache": False}}]
    exp = load_config(write_config(tmp_path / "e.yaml", planners=planners, runs=1))
    summary = run_experiment(exp, tmp_path / "e.sqlite", workers=2, progress=False)
    assert summary.played == summary.total == 11
    rows = Store(tmp_path / "e.sqlite").episodes("t")
    assert {r["planner_settings"]["backend"] for r in rows} == {"echo"}
