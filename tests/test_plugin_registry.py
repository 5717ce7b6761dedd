"""The one registry (causalplan.plugins.Registry) for planners and LLM backends: declared names, clashes
reported in one line, bare factories' options checked, refusals that say how to declare."""

from __future__ import annotations

import logging
from pathlib import Path

import pytest
from typer.testing import CliRunner

from causalplan.cli import app
from causalplan.errors import ConfigError, UnknownPlannerError
from causalplan.llm.backends.registry import BACKENDS, backends
from causalplan.planners.registry import REGISTRY, make_planner, planner_info, planners
from plugin_site import add_dist

PLUGIN = '''
from causalplan.planners.options import NoOptions
from causalplan.planners.random_planner import RandomPlanner
from causalplan.planners.registry import PlannerInfo


class Other(RandomPlanner):
    name = "other"


def bare(alpha: float = 0.5, label: str = "x"):
    """A bare factory: its options are its keyword parameters."""
    planner = Other()
    planner.alpha = alpha
    return planner


def loose(**options):
    return Other()


GREEDY = PlannerInfo("greedy", "cp_test_plugin:Other", NoOptions, "A plugin named like a built-in.")
TS = PlannerInfo("ts", "cp_test_plugin:Other", NoOptions, "Declared as ts.")
TWIN = PlannerInfo("twin", "cp_test_plugin:Other", NoOptions, "The first twin.")
NOT_A_BACKEND = 42
'''


@pytest.fixture
def plugin(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    site = tmp_path / "site"
    (site / "cp_test_plugin").mkdir(parents=True)
    (site / "cp_test_plugin" / "__init__.py").write_text(PLUGIN, encoding="utf-8")
    add_dist(site, "cp-test-plugin", "1.2", {
        "causalplan.planners": {"greedy": "cp_test_plugin:GREEDY", "misnamed": "cp_test_plugin:TS",
                                "bare": "cp_test_plugin:bare", "loose": "cp_test_plugin:loose",
                                "twin": "cp_test_plugin:TWIN"},
        "causalplan.llm_backends": {"number": "cp_test_plugin:NOT_A_BACKEND"},
    })
    add_dist(site, "cp-zz-twin", "0.1", {"causalplan.planners": {"twin2": "cp_test_plugin:TWIN"}})
    monkeypatch.syspath_prepend(str(site))
    REGISTRY.rescan()
    BACKENDS.rescan()


def test_a_plugin_named_like_a_built_in_is_not_used_and_said_so_in_one_line(plugin: None, caplog) -> None:
    problems = REGISTRY.problems()
    line = next(p for p in problems if "'greedy'" in p)
    assert line == ("planner plugin greedy = cp_test_plugin:GREEDY of cp-test-plugin 1.2 is named 'greedy' like a "
                    "built-in; it is not used (rename it in its declaration)")
    with caplog.at_level(logging.WARNING, logger="causalplan"):
        assert planner_info("greedy").factory == "causalplan.planners.greedy:GreedyPlanner"  # the built-in
        planner_info("greedy")
    assert [r.getMessage() for r in caplog.records] == [line]  # at use, once
    out = CliRunner().invoke(app, ["planners"])
    assert out.exit_code == 0 and f"warning: {line}" in out.output
    assert any("twin2 = cp_test_plugin:TWIN of cp-zz-twin 0.1 is named 'twin' like another plugin" in p for p in problems)


def test_a_planner_is_known_by_its_declared_name_only(plugin: None) -> None:
    with pytest.raises(UnknownPlannerError, match="unknown planner 'misnamed' \\(the entry point 'misnamed' declares "
                                                  "the planner 'ts'\\)"):
        planner_info("misnamed")
    assert make_planner("ts").name == "ts"  # its factory's planner says "other": it is stored as declared
    out = CliRunner().invoke(app, ["run", "--object", "wall_lamp", "--task", "troubleshooting", "--fault", "Cord",
                                   "--planner", "ts", "--json"])
    assert out.exit_code == 0, out.output
    assert '"planner": "ts"' in out.output and '"plugins": [{"name": "cp-test-plugin", "version": "1.2"}]' in out.output


def test_a_bare_factorys_options_are_checked_like_declared_ones(plugin: None) -> None:
    assert planners()["bare"].factory.__name__ == "bare"  # type: ignore[union-attr]
    assert make_planner("bare", alpha=0.25).alpha == 0.25  # type: ignore[attr-defined]
    with pytest.raises(ConfigError) as bad:
        make_planner("bare", beta=0.5)
    assert str(bad.value) == "planner bare: unknown option beta=0.5; its options: alpha, label"
    with pytest.raises(ConfigError, match=r"^planner bare: option alpha='high': must be a number \(a number, not text\)$"):
        make_planner("bare", alpha="high")
    out = CliRunner().invoke(app, ["planners", "bare"])
    assert "options (read from the factory's signature, not declared)" in out.output and "alpha" in out.output


def test_a_factory_taking_any_keyword_is_refused_with_how_to_declare_it(plugin: None) -> None:
    assert "loose" not in planners()
    line = next(p for p in REGISTRY.problems() if p.startswith("planner plugin loose"))
    assert "its factory takes **options, so its options cannot be checked; declare its options instead" in line
    with pytest.raises(UnknownPlannerError, match="takes \\*\\*options"):
        planner_info("loose")


def test_a_backend_entry_point_must_name_a_backend_info(plugin: None) -> None:
    assert "number" not in backends()
    (line,) = BACKENDS.problems()
    assert line.startswith("LLM backend plugin number = cp_test_plugin:NOT_A_BACKEND of cp-test-plugin 1.2: names a "
                           "int, not a BackendInfo")
    out = CliRunner().invoke(app, ["backends"])
    assert out.exit_code == 0 and f"warning: {line}" in out.output


def test_run_time_registrations_go_to_workers_and_replace(plugin: None) -> None:
    from causalplan.planners.options import NoOptions
    from causalplan.planners.registry import install_registrations, register_planner, runtime_registrations

    register_planner("mine", "causalplan.planners.random_planner:RandomPlanner", options=NoOptions)
    planner_infos, backend_infos = runtime_registrations()
    assert [p.name for p in planner_infos] == ["mine"] and backend_infos == []
    install_registrations(([planner_infos[0]], []))
    assert make_planner("mine").name == "mine"
