"""The one registry (causalplan.plugins.Registry) for planners and LLM backends: declared names, clashes
reported in one line, bare factories' options checked, refusals that say how to declare."""

from __future__ import annotations

import logging
from pathlib import Path

import pytest
from typer.testing import CliRunner

from causalplan.cli import app
from causalplan.errors import ConfigError, UnknownPlannerError
from causalplan.llm.backends.registry import BACKENDS, backends, match_spec
from causalplan.planners.registry import REGISTRY, make_planner, planner_info, planners, plugin_distributions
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
                    "built-in; it is not used by that name (rename it in its declaration, or choose it as "
                    "cp-test-plugin:greedy)")
    with caplog.at_level(logging.WARNING, logger="causalplan"):
        assert planner_info("greedy").factory == "causalplan.planners.greedy:GreedyPlanner"  # the built-in
        planner_info("greedy")
    assert [r.getMessage() for r in caplog.records] == [line]  # at use, once
    out = CliRunner().invoke(app, ["planners"])
    assert out.exit_code == 0 and f"warning: {line}" in out.output
    assert make_planner("cp-test-plugin:greedy").name == "cp-test-plugin:greedy"  # the plugin, chosen by name


TWINS = ("2 plugins declare the planner 'twin': cp-test-plugin 1.2 (twin = cp_test_plugin:TWIN) and cp-zz-twin 0.1 "
         "(twin2 = cp_test_plugin:TWIN); neither is used by that name (installing a package never swaps a plugin "
         "silently): uninstall one, or choose one by its qualified name: cp-test-plugin:twin or cp-zz-twin:twin")


def test_two_plugins_declaring_one_name_are_both_refused_in_a_line_naming_both(plugin: None) -> None:
    """cp-test-plugin sorts before cp-zz-twin: it used to win, so installing it swapped cp-zz-twin's planner
    'twin' for its own with nothing but a debug line."""
    assert "twin" not in planners() and TWINS in REGISTRY.problems()
    with pytest.raises(UnknownPlannerError) as refused:
        planner_info("twin")
    assert str(refused.value) == TWINS
    out = CliRunner().invoke(app, ["run", "--object", "wall_lamp", "--task", "troubleshooting", "--fault", "Cord",
                                   "--planner", "twin"])
    assert out.exit_code == 2 and out.output.strip().splitlines() == [f"error: {TWINS}"], out.output
    listing = CliRunner().invoke(app, ["planners"])
    assert listing.exit_code == 0 and f"warning: {TWINS}" in listing.output
    assert "cp-test-plugin:twin — The first twin." in listing.output  # listed under the qualified names
    assert "cp-zz-twin:twin — The first twin." in listing.output and "\ntwin — " not in listing.output


def test_a_qualified_name_chooses_one_plugin_and_is_what_is_stored(plugin: None) -> None:
    out = CliRunner().invoke(app, ["run", "--object", "wall_lamp", "--task", "troubleshooting", "--fault", "Cord",
                                   "--planner", "cp-zz-twin:twin", "--json"])
    assert out.exit_code == 0, out.output
    assert '"planner": "cp-zz-twin:twin"' in out.output
    assert '"plugins": [{"name": "cp-zz-twin", "version": "0.1"}]' in out.output
    assert make_planner("CP_ZZ_Twin:twin").name == "cp-zz-twin:twin"  # the distribution's name as pip compares it
    with pytest.raises(UnknownPlannerError, match="unknown planner 'cp-zz-twin:ts'"):
        planner_info("cp-zz-twin:ts")  # that distribution declares no 'ts'
    assert planner_info("cp-test-plugin:ts").name == "cp-test-plugin:ts"  # a plugin without a clash, qualified


def test_a_config_naming_a_clashing_planner_fails_with_the_line_and_a_qualified_name_plays(
        plugin: None, tmp_path: Path) -> None:
    import yaml

    from causalplan.experiments import load_config

    def config(name: str) -> Path:
        path = tmp_path / "c.yaml"
        path.write_text(yaml.safe_dump({"name": "t", "objects": ["wall_lamp"], "tasks": ["troubleshooting"],
                                        "planners": [{"name": name}]}), encoding="utf-8")
        return path

    with pytest.raises(ConfigError) as refused:
        load_config(config("twin"))
    assert str(refused.value).endswith(TWINS)
    assert load_config(config("cp-test-plugin:twin")).planners[0].name == "cp-test-plugin:twin"


BACKEND_PLUGIN = '''
from pydantic import Field

from causalplan.llm.backends.base import Backend, LLMResponse
from causalplan.llm.backends.registry import BackendInfo, SpecForm
from causalplan.options import Options


class WordOptions(Options):
    word: str = Field(description="The answer.")


class Word(Backend):
    name = "word"

    def __init__(self, word):
        self.model = word

    def generate(self, request):
        return LLMResponse(text=self.model, model=self.model)


WORD = BackendInfo("word", "Answers one word.", (SpecForm("word:WORD", r"word:(?P<word>.+)"),), WordOptions,
                   "cp_word_plugin:Word")
'''


@pytest.fixture
def word_twins(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    site = tmp_path / "site"
    (site / "cp_word_plugin").mkdir(parents=True)
    (site / "cp_word_plugin" / "__init__.py").write_text(BACKEND_PLUGIN, encoding="utf-8")
    add_dist(site, "cp-word", "1.0", {"causalplan.llm_backends": {"word": "cp_word_plugin:WORD"}})
    add_dist(site, "cp-another-word", "2.0", {"causalplan.llm_backends": {"word": "cp_word_plugin:WORD"}})
    monkeypatch.syspath_prepend(str(site))
    BACKENDS.rescan()


WORDS = ("2 plugins declare the LLM backend 'word': cp-another-word 2.0 (word = cp_word_plugin:WORD) and cp-word 1.0 "
         "(word = cp_word_plugin:WORD); neither is used by that name (installing a package never swaps a plugin "
         "silently): uninstall one, or choose one by its qualified name: cp-another-word:word or cp-word:word")


def test_two_backend_plugins_declaring_one_name_are_both_refused_in_a_line_naming_both(word_twins: None) -> None:
    with pytest.raises(ConfigError) as refused:
        match_spec("word:hello")
    assert str(refused.value) == f"LLM spec 'word:hello': {WORDS}"
    out = CliRunner().invoke(app, ["run", "--object", "wall_lamp", "--task", "troubleshooting", "--fault", "Cord",
                                   "--planner", "llm", "--llm", "word:hello"])
    assert out.exit_code == 2 and out.output.strip().splitlines()[-1].endswith(WORDS), out.output
    listing = CliRunner().invoke(app, ["backends"])
    assert listing.exit_code == 0 and f"warning: {WORDS}" in listing.output
    assert "cp-word:word — Answers one word.\n  --llm cp-word:word:WORD;" in listing.output
    one = CliRunner().invoke(app, ["backends", "word"])
    assert one.exit_code == 2 and one.output.strip() == f"error: {WORDS}", one.output


def test_a_qualified_spec_chooses_one_backend_plugin(word_twins: None) -> None:
    info, found = match_spec("cp-word:word:hello")
    assert (info.name, found) == ("cp-word:word", {"word": "hello"})
    assert plugin_distributions("llm", {"llm": "cp-word:word:hello"}) == [{"name": "cp-word", "version": "1.0"}]
    out = CliRunner().invoke(app, ["run", "--object", "wall_lamp", "--task", "troubleshooting", "--fault", "Cord",
                                   "--planner", "llm", "--llm", "cp-another-word:word:hello", "--no-cache", "--json"])
    assert out.exit_code == 0, out.output
    assert '"plugins": [{"name": "cp-another-word", "version": "2.0"}]' in out.output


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
