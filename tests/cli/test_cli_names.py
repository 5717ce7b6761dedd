"""The command line for a person — did you mean, names as people write them, --version,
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
    # the mixed grid of the issue: 20 fast greedy episodes first, then 10 LLM episodes of 3.5 s, one at a time
    eta = EtaEstimate(["greedy"] * 20 + ["llm"] * 10)
    for i in range(20):
        eta.played("greedy", 0.05, finished_at=0.05 * (i + 1))
    assert eta.seconds_left() is None  # the LLM's episodes are still to come: unknown, not "0.2 s left"
    eta.played("llm", 3.5, finished_at=5.0)
    assert eta.seconds_left() == pytest.approx(9 * 3.5)  # a count-based rate (21 in 5 s) would say 2.1 s
    for i in range(9):
        eta.played("llm", 3.5, finished_at=5.0 + 3.5 * (i + 1))
    assert eta.seconds_left() == 0.0


def test_eta_divides_by_the_worker_count_before_any_overlap_was_seen() -> None:
    """One slow episode measured, nothing seen overlapping it yet: the executor's two workers still play
    two at a time (with the overlap alone the estimate was twice the time left: 11 × 2 s)."""
    eta = EtaEstimate(["greedy"] * 10 + ["pomcp"] * 12, workers=2)
    for i in range(10):
        eta.played("greedy", 0.001, finished_at=0.01 * (i + 1))
    eta.played("pomcp", 2.0, finished_at=2.2)
    assert eta.parallelism() == 2 and eta.seconds_left() == pytest.approx(11 * 2.0 / 2)
    assert EtaEstimate(["pomcp"] * 2, workers=4).parallelism() == 4
    for _ in range(11):
        eta.played("pomcp", 2.0, finished_at=3.0)
    assert eta.seconds_left() == 0.0


def test_eta_divides_by_the_episodes_seen_running_at_once_and_ignores_a_slow_first_one() -> None:
    eta = EtaEstimate(["pomcp"] * 12)
    eta.played("pomcp", 6.0, finished_at=6.0)  # each worker's first episode compiles code
    eta.played("pomcp", 6.0, finished_at=6.1)
    for end in (7.0, 7.1, 8.0, 8.1):  # then 1 s each, two at a time
        eta.played("pomcp", 1.0, finished_at=end)
    assert eta.parallelism() == 2
    assert eta.seconds_left() == pytest.approx(6 * 1.0 / 2)  # the median, not the mean (2.7 s)
    for end in (9.0, 9.1, 10.0, 10.1, 11.0):
        eta.played("pomcp", 1.0, finished_at=end)
    assert eta.seconds_left() == pytest.approx(1.0)  # one episode left: it runs alone
