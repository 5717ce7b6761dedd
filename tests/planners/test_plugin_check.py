"""The plugin checker (``causalplan plugins check NAME``, :func:`causalplan.planners.check.check_plugin`): the example
plugins and the built-ins pass it, and each fault a plugin can have fails the check that is about it, in a line
that says what to do."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from causalplan.cli import app
from causalplan.errors import ConfigError, UnknownPlannerError
from causalplan.llm.backends.registry import BACKENDS
from causalplan.planners.check import PluginCheck, check_plugin
from causalplan.planners.options import LLMOptions, NoOptions
from causalplan.planners.registry import REGISTRY, register_planner
from plugin_site import EXAMPLES, install_example

HERE = Path(__file__).resolve().parent
TABLE = EXAMPLES / "causalplan-table" / "answers.csv"
CHECKS = ["declaration", "builds", "plays", "actions", "records", "same twice", "bad options"]


def statuses(report: PluginCheck) -> dict[str, str]:
    return {f.check: f.status for f in report.findings}


def line(report: PluginCheck, check: str) -> str:
    return next(f.line for f in report.findings if f.check == check)


@pytest.fixture
def examples(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    site = tmp_path / "site"
    for example in ("causalplan-thompson", "causalplan-table"):
        monkeypatch.syspath_prepend(str(install_example(site, example)))
    monkeypatch.syspath_prepend(str(site))
    REGISTRY.rescan()
    BACKENDS.rescan()


def _register(name: str, factory: str, **declaration: object) -> None:
    register_planner(name, f"check_helpers:{factory}", **{"options": NoOptions, **declaration})


# ----- what passes -------------------------------------------------------------------------------------
def test_the_example_plugins_pass_every_check(examples: None) -> None:
    thompson = check_plugin("thompson")
    assert thompson.ok and statuses(thompson) == dict.fromkeys(CHECKS, "ok"), thompson.text()
    assert thompson.subject == "planner thompson (causalplan-thompson 0.1.0)"
    assert line(thompson, "same twice") == ("the same seed plays the same 4 episodes again in a fresh interpreter "
                                            "with another hash seed")
    assert line(thompson, "bad options") == ("refused in one line: an unknown option, and a wrong value of alpha, "
                                             "weight, prior")
    table = check_plugin("table", llm=f"table:{TABLE}")
    assert table.ok and statuses(table) == dict.fromkeys([*CHECKS, "cache key"], "ok"), table.text()
    assert line(table, "cache key") == ("each declared option changes the key (file, confidence); the key holds "
                                        "causalplan-table 0.1.0")
    assert line(table, "same twice").endswith("; all 9 answers from the response cache")


def test_the_command_prints_a_line_per_check_and_exits_1_on_a_failure(examples: None) -> None:
    out = CliRunner().invoke(app, ["plugins", "check", "thompson", "-o", "weight=4"])
    assert out.exit_code == 0, out.output
    lines = out.output.strip().splitlines()
    assert [x.split(":")[0] for x in lines[:-1]] == [f"ok    {c}" for c in CHECKS]
    assert lines[-1] == "planner thompson (causalplan-thompson 0.1.0): 7 checks passed"
    _register("stringly", "Stringly")
    failed = CliRunner().invoke(app, ["plugins", "check", "stringly"])
    assert failed.exit_code == 1 and "FAIL  plays: decide() gave the action 'Replace(Cord)' (str)" in failed.output
    bad = CliRunner().invoke(app, ["plugins", "check", "table"])  # the spec is needed: bad input, one line
    assert bad.exit_code == 2
    assert bad.output.strip() == "error: LLM backend table: give the spec to play it with, --llm table:FILE"


def test_built_in_planners_pass() -> None:
    for name in ("greedy", "random", "oracle"):
        report = check_plugin(name)
        assert report.ok and statuses(report) == dict.fromkeys(CHECKS, "ok"), report.text()


def test_a_name_that_is_neither_is_bad_input() -> None:
    with pytest.raises(UnknownPlannerError, match=r"unknown planner 'nope'.*nor is it an LLM backend"):
        check_plugin("nope")
    with pytest.raises(ConfigError, match="planner greedy: option alpha=2: must be a number between 0 and 1"):
        check_plugin("greedy", options={"alpha": 2})


# ----- what fails ----------------------------------------------------------------------------------------
def test_randomness_outside_the_episodes_generator_fails_same_twice() -> None:
    _register("global-random", "GlobalRandom")
    report = check_plugin("global-random")
    assert statuses(report)["same twice"] == "fail" and statuses(report)["plays"] == "ok"
    assert "otherwise the second time, in a fresh interpreter with another hash seed: steps[" in line(report, "same twice")
    assert line(report, "same twice").endswith("never from random, a set's order or the clock")


def test_a_sets_order_fails_same_twice_only_in_a_fresh_interpreter(tmp_path: Path) -> None:
    """Within one process a set's order is the same each time: only a second interpreter (PYTHONHASHSEED 0 here,
    1 there) shows it. The command runs in a process of its own so that this one's hash seed is fixed."""
    script = ("from causalplan.planners.registry import register_planner\n"
              "from causalplan.planners.options import NoOptions\n"
              "register_planner('set-order', 'check_helpers:SetOrder', options=NoOptions)\n"
              "from causalplan.planners.check import check_plugin\n"
              "import json; r = check_plugin('set-order')\n"
              "print(json.dumps({f.check: [f.status, f.line] for f in r.findings}))\n"
              "from causalplan.planners import check\n"
              "check._fresh_play = lambda *args: {'unavailable': 'the second play in this process'}\n"
              "r = check_plugin('set-order')\n"
              "print(json.dumps({f.check: [f.status, f.line] for f in r.findings}))\n")
    env = {**os.environ, "PYTHONHASHSEED": "0", "PYTHONPATH": os.pathsep.join([str(HERE), *sys.path])}
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, env=env, timeout=600, check=True)
    found, here = (json.loads(x) for x in done.stdout.strip().splitlines()[-2:])
    assert found["same twice"][0] == "fail", found
    assert "played wall_lamp" in found["same twice"][1] and ": steps[" in found["same twice"][1]
    assert found["plays"][0] == found["actions"][0] == found["records"][0] == "ok"
    assert here["same twice"][0] == "ok"  # played twice in one process, the set's order is the same


def test_an_action_outside_the_task_fails_actions_and_a_non_action_fails_plays() -> None:
    _register("hallucinating", "Hallucinating")
    report = check_plugin("hallucinating")
    assert statuses(report)["actions"] == "fail"
    assert line(report, "actions").startswith("36 of 36 actions are not actions of the task, the first "
                                              "Replace(Flux_capacitor) at step 1 of wall_lamp assembly")
    _register("stringly", "Stringly")
    report = check_plugin("stringly")
    assert statuses(report)["plays"] == "fail" and "actions" not in statuses(report)
    assert line(report, "plays") == ("decide() gave the action 'Replace(Cord)' (str), not an Action: use "
                                     "problem.action_for(attribute)")


def test_settings_or_a_decision_log_json_cannot_hold_fail() -> None:
    _register("set-settings", "SetSettings")
    report = check_plugin("set-settings")
    assert statuses(report)["builds"] == "fail"
    assert line(report, "builds").startswith("settings() is not plain JSON (TypeError: Object of type set is not "
                                             "JSON serializable)")
    _register("numpy-log", "NumpyLog")
    report = check_plugin("numpy-log")
    assert statuses(report)["records"] == "fail" and statuses(report)["builds"] == "ok"
    assert "not JSON (PydanticSerializationError: Unable to serialize unknown type: <class 'numpy.int64'>" in line(
        report, "records")


def test_options_that_are_not_checked_fail_or_warn() -> None:
    from check_helpers import LooseOptions

    _register("loose", "Good", options=LooseOptions)
    report = check_plugin("loose")
    assert statuses(report)["bad options"] == "fail"
    assert line(report, "bad options").startswith("no_such_option=1 is accepted")
    register_planner("untyped", "check_helpers:untyped")
    report = check_plugin("untyped")
    assert report.ok and statuses(report)["bad options"] == "warn" and statuses(report)["declaration"] == "warn"
    assert line(report, "bad options").endswith("depth take any value (no type): annotate them or declare an Options model")


def _answers(tmp_path: Path) -> str:
    parts = ["Cord", "Lightbulb", "Backplate", "Lamp_body"] * 3
    answers = [json.dumps({"reasoning": "r", "next_step": {"action": "Replace", "parts": [p]}}) for p in parts]
    path = tmp_path / "answers.json"
    path.write_text(json.dumps(answers), encoding="utf-8")
    return f"scripted:{path}"


def test_an_llm_planner_whose_cache_key_leaves_the_backends_options_out_fails(tmp_path: Path) -> None:
    spec = _answers(tmp_path)
    report = check_plugin("llm", llm=spec)
    assert statuses(report)["cache key"] == "ok" and line(report, "cache key") == "each declared option changes the key (file)"
    _register("sloppy", "sloppy_llm", options=LLMOptions, llm=True, concurrency="backend")
    report = check_plugin("sloppy", llm=spec)
    assert statuses(report)["cache key"] == "fail"
    assert line(report, "cache key").startswith("planner sloppy does not hand the backend's declared options and its "
                                                "plugin to the response cache")


def test_a_cache_that_drops_the_options_from_its_key_fails(examples: None, monkeypatch: pytest.MonkeyPatch) -> None:
    """The defect of a key that covers neither options nor plugin (CachedBackend.key without them)."""
    from causalplan.llm.cache import CachedBackend, cache_key

    monkeypatch.setattr(CachedBackend, "key", lambda self, request: cache_key(self.name, self.model, request, self.identity))
    report = check_plugin("table", llm=f"table:{TABLE}")
    assert statuses(report)["cache key"] == "fail"
    assert line(report, "cache key") == ("changing file, confidence leaves the cache key as it was: one value's "
                                         "answers would be served for the other")


def test_the_tutorials_example_output_is_what_the_command_prints(examples: None) -> None:
    text = (Path(__file__).resolve().parents[2] / "docs" / "plugins.md").read_text(encoding="utf-8")
    shown = text.split("causalplan plugins check thompson\n```\n```\n", 1)[1].split("```", 1)[0]
    out = CliRunner().invoke(app, ["plugins", "check", "thompson"])
    assert out.exit_code == 0 and out.output == shown
