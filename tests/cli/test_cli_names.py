"""Issue 19 §8: the command line for a person — did you mean, names as people write them, --version,
narrow terminals, presets described and listed, plurals, an ETA that weighs each planner's episodes."""

from __future__ import annotations

import re

import pytest
import yaml
from rich.console import Console
from typer.testing import CliRunner

import causalplan
from causalplan.cli import app, objects_cmd
from causalplan.experiments import list_presets, preset_path
from causalplan.experiments.eta import EtaEstimate
from cli_helpers import one_error

runner = CliRunner()

RUN = ["run", "--object", "wall_lamp", "--task", "troubleshooting"]


@pytest.mark.parametrize(
    ("args", "suggestion"),
    [
        (["run", "--object", "wal_lamp", "--task", "assembly"], "unknown object 'wal_lamp' (did you mean 'wall_lamp'?)"),
        (["run", "--object", "wall_lamp", "--task", "asembly"], "'asembly' (did you mean 'assembly'?)"),
        ([*RUN, "--planner", "gredy"], "unknown planner 'gredy' (did you mean 'greedy'?)"),
        ([*RUN, "--planner", "llm", "--llm", "smolm2"], "unknown LLM spec 'smolm2' (did you mean 'smollm2'?)"),
        (["backends", "opnai"], "unknown LLM backend 'opnai' (did you mean 'openai'?)"),
        (["experiment", "run", "quik"], "unknown preset 'quik' (did you mean 'quick'?)"),
        ([*RUN, "--causal-model", "exprt"], "no troubleshooting causal model named 'exprt' (did you mean 'expert'?)"),
        ([*RUN, "--fault", "Cordd"], "'Cordd' is not a fault location (did you mean 'Cord'?)"),
    ],
)
def test_a_mistyped_name_gets_did_you_mean(args: list[str], suggestion: str) -> None:
    line = one_error(runner.invoke(app, args), suggestion)
    assert "Value error" not in line  # typer's choice check raises a ValueError: not the user's business


def test_a_name_nothing_resembles_gets_no_guess() -> None:
    line = one_error(runner.invoke(app, [*RUN, "--planner", "xyzzy"]), "unknown planner 'xyzzy'; choose one of greedy")
    assert "did you mean" not in line


@pytest.mark.parametrize("name", ["Wall_Lamp", "wall lamp", "Wall Lamp", "WALL-LAMP"])
def test_object_names_in_any_case_and_the_display_name(name: str) -> None:
    r = runner.invoke(app, ["run", "--object", name, "--task", "Assembly", "--planner", "oracle"])
    assert r.exit_code == 0, r.output
    assert "wall_lamp assembly fault=- seed=0: solved in 3 steps" in r.output


def test_an_existing_file_wins_over_a_catalogue_name(tmp_path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    (tmp_path / "Wall Lamp").write_text("not: an object\n", encoding="utf-8")
    one_error(runner.invoke(app, ["show", "Wall Lamp"]), "Wall Lamp")


def test_version() -> None:
    r = runner.invoke(app, ["--version"])
    assert r.exit_code == 0 and r.stdout == f"causalplan {causalplan.__version__}\n"


def test_objects_keeps_the_names_whole_in_40_columns(monkeypatch: pytest.MonkeyPatch) -> None:
    console = Console(width=40, force_terminal=True, no_color=True, record=True)
    monkeypatch.setattr(objects_cmd, "console", console)
    objects_cmd.objects_command()
    text = console.export_text()
    assert max(len(line) for line in text.splitlines()) <= 40
    for name in causalplan.list_objects():
        assert re.search(rf"│ {name}\s+│", text), text
    assert "…" not in text


def test_list_presets_shows_every_description_whole_and_for_users() -> None:
    out = runner.invoke(app, ["experiment", "list-presets"]).stdout
    shown = " ".join(out.split())
    for name in list_presets():
        description = yaml.safe_load(preset_path(name).read_text(encoding="utf-8"))["description"]
        assert " ".join(description.split()) in shown, name
        assert not re.search(r"\b[Ii]ssue \d+|§\d+ *,", description), f"{name}: an internal reference in {description!r}"


def test_run_help_names_every_preset() -> None:
    out = " ".join(runner.invoke(app, ["experiment", "run", "--help"]).stdout.split())
    names = list(list_presets())
    assert len(names) >= 6
    assert f"a preset name: {', '.join(names)}" in out


def test_one_step_is_singular() -> None:
    r = runner.invoke(app, [*RUN, "--planner", "oracle", "--fault", "Cord"])
    assert r.exit_code == 0, r.output
    assert "solved in 1 step;" in r.output


def test_eta_weighs_each_planners_remaining_episodes_by_its_measured_time() -> None:
    # the mixed grid of the issue: 20 fast greedy episodes done first, then 10 LLM episodes of ~3.5 s each
    eta = EtaEstimate(["greedy"] * 20 + ["llm"] * 10)
    for _ in range(20):
        eta.played("greedy", 0.05)
    eta.played("llm", 3.5)
    # 20 × 0.05 + 3.5 = 4.5 s of episode time in 4.5 s of wall time: one at a time; 9 LLM episodes left
    assert eta.seconds_left(4.5) == pytest.approx(9 * 3.5)
    # a count-based rate (21 episodes in 4.5 s) would say 9 × 4.5 / 21 ≈ 1.9 s
    assert eta.seconds_left(2.25) == pytest.approx(9 * 3.5 / 2)  # two at a time: half
    for _ in range(9):
        eta.played("llm", 3.5)
    assert eta.seconds_left(35.0) == 0.0


def test_eta_before_a_planner_is_measured_uses_the_mean_of_all() -> None:
    eta = EtaEstimate(["a", "a", "b", "b"])
    assert eta.seconds_left(1.0) is None  # nothing measured yet
    eta.played("a", 2.0)
    assert eta.seconds_left(2.0) == pytest.approx(3 * 2.0)
