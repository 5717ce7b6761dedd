"""Figures a reader can trust — reference lines, n on every bar and cell, captions that say
what the error bars are, intervals inside the possible range, alt text, the tables' labels."""

from __future__ import annotations

import csv
import html
import math
import re
from pathlib import Path

import pytest
from typer.testing import CliRunner

from causalplan.cli import app
from causalplan.objects import CATALOGUE, Task, load_object
from causalplan.pomdp import make_problems
from causalplan.pomdp.reward import lowest_reward_pct
from causalplan.report import build_report
from causalplan.report.stats import MeanCI, clip_ci


def _csv(path: Path) -> list[dict[str, str]]:
    with path.open(encoding="utf-8", newline="") as f:
        return list(csv.DictReader(f))


def _svg_texts(path: Path) -> list[str]:
    """The text elements of a matplotlib SVG (svg.fonttype none: text is kept as text), unescaped."""
    return [html.unescape(t) for t in re.findall(r"<text[^>]*>([^<]*)</text>", path.read_text(encoding="utf-8"))]


@pytest.fixture(scope="module")
def report(report_store: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("readable") / "out"
    build_report(report_store, out)
    return out


@pytest.fixture(scope="module")
def llm_report(llm_store: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("readable-llm") / "out"
    build_report(llm_store, out)
    return out


def _references_printed() -> dict[tuple[str, str], tuple[float, float]]:
    """(object, task) -> (greedy+hcm %, random %) as ``causalplan references`` prints them."""
    out = CliRunner().invoke(app, ["references"]).output
    rows = {}
    for line in out.splitlines():
        cells = [c.strip() for c in re.split(r"[│|]", line) if c.strip()]
        if len(cells) >= 7 and cells[0] in CATALOGUE:
            rows[(cells[0], cells[1])] = (float(cells[4]), float(cells[6]))
    return rows


@pytest.mark.parametrize("task", ["assembly", "troubleshooting"])
def test_average_figures_draw_the_references_that_causalplan_references_prints(report: Path, task: str) -> None:
    printed = _references_printed()
    objects = sorted({r["object"] for r in _csv(report / "cells.csv") if r["task"] == task})
    greedy = sum(printed[(o, task)][0] for o in objects) / len(objects)  # the grid plays every fault location
    rand = sum(printed[(o, task)][1] for o in objects) / len(objects)
    texts = _svg_texts(report / f"fig_average_{task}.svg")
    shown = {k: float(t.rsplit(" ", 1)[1]) for t in texts for k in ("greedy ceiling", "random play") if t.startswith(k)}
    assert shown.keys() == {"greedy ceiling", "random play"}, texts
    assert shown["greedy ceiling"] == pytest.approx(greedy, abs=0.1)  # the printed values are rounded to .1
    assert shown["random play"] == pytest.approx(rand, abs=0.1)
    assert shown["greedy ceiling"] > shown["random play"]


def test_n_on_every_bar_and_cell(report: Path) -> None:
    averages, cells = _csv(report / "averages.csv"), _csv(report / "cells.csv")
    for task in ("assembly", "troubleshooting"):
        bars = _svg_texts(report / f"fig_average_{task}.svg")
        for row in (r for r in averages if r["task"] == task):
            episodes = sum(int(c["episodes"]) for c in cells if c["task"] == task and c["planner"] == row["planner"])
            assert row["episodes"] == str(episodes)
            assert f"n={row['objects']} obj, {episodes} ep" in bars, (row, bars)
        counts = sorted(t for t in _svg_texts(report / f"fig_heatmap_{task}.svg") if t.startswith("n="))
        assert counts == sorted(f"n={c['episodes']}" for c in cells if c["task"] == task)


def test_captions_say_what_the_error_bars_are_and_every_figure_has_alt_text(report: Path, llm_report: Path) -> None:
    for out in (report, llm_report):
        page = (out / "report.html").read_text(encoding="utf-8")
        figures = re.findall(r'<figure class="plot[^"]*" id="([^"]+)"[^>]*><div class="figscroll"><svg ([^>]*)>'
                             r"<title>([^<]*)</title>.*?<figcaption>([^<]*)</figcaption>", page, re.S)
        assert len(figures) == page.count("<figure"), "a figure without role, label and title"
        for ident, attrs, title, caption in figures:
            assert 'role="img"' in attrs and f'aria-label="{caption}"' in attrs and title == caption, ident
            if ident.startswith("fig_average"):
                assert "Error bars: 95 % interval of the mean over objects" in caption and "greedy ceiling" in caption
            if ident.startswith("fig_heatmap"):
                assert "n: episodes per cell" in caption


def test_intervals_stay_inside_the_possible_range_and_are_marked_when_cut(llm_report: Path) -> None:
    # two episodes per cell (one run of two faults): the t interval's factor is t(0.975, 1) = 12.7
    lowest = -100.0  # troubleshooting: every one of the P + n allowed steps wasted
    cells = _csv(llm_report / "cells.csv")
    for row in cells + _csv(llm_report / "averages.csv"):
        if row["ci_missing"]:  # no interval where there is none (the two episodes scored the same)
            assert row["ci_low"] == row["ci_high"] == "" and row["ci_missing"] == "no spread", row
            continue
        assert lowest <= float(row["ci_low"]) <= float(row["reward_pct"]) <= float(row["ci_high"]) <= 100.0, row
    cut = [r for r in cells if r["ci_clipped"]]
    assert cut and {r["ci_clipped"] for r in cut} <= {"low", "high", "low+high"}
    llm = next(r for r in cells if r["planner"] == "llm")
    assert llm["ci_clipped"] == "low+high" and (llm["ci_low"], llm["ci_high"]) == ("-100.0", "100.0")
    md = (llm_report / "report.md").read_text(encoding="utf-8")
    assert "[-100.0†, 100.0†]" in md and "is cut to it" in md
    assert "[-100.0†, 100.0†]</td>" in (llm_report / "report.html").read_text(encoding="utf-8")  # one CI column


@pytest.mark.parametrize("task", list(Task))
@pytest.mark.parametrize("name", CATALOGUE)
def test_lowest_reward_from_the_stored_maxima_is_the_step_limit_wasted(name: str, task: Task) -> None:
    for problem in make_problems(load_object(name), task)[:2]:
        expected = -100.0 * problem.step_limit / problem.max_reward
        assert lowest_reward_pct(str(task), problem.max_reward, problem.basu_max_reward) == pytest.approx(expected)


def test_clip_ci_names_the_bounds_it_cut() -> None:
    ci = MeanCI(2, 0.0, -1270.6, 1270.6, 100.0)
    assert clip_ci(ci, -100.0, 100.0) == (MeanCI(2, 0.0, -100.0, 100.0, 100.0), "low+high")
    assert clip_ci(MeanCI(3, 90.0, 80.0, 104.0, 3.0), -50.0, 100.0)[1] == "high"
    assert clip_ci(MeanCI(3, 50.0, 40.0, 60.0, 3.0), -50.0, 100.0) == (MeanCI(3, 50.0, 40.0, 60.0, 3.0), "")
    nan = MeanCI(1, 5.0, math.nan, math.nan, math.nan)
    assert clip_ci(nan, -100.0, 100.0) == (nan, "")


def test_figure_labels_are_the_tables_labels(llm_report: Path, report: Path) -> None:
    failure_texts = _svg_texts(llm_report / "fig_failures.svg")
    for row in _csv(llm_report / "failures.csv"):
        label = " · ".join(row[k] for k in ("planner", "llm", "object", "task"))
        assert f"{label} (n={row['answers']})" in failure_texts  # wall_lamp, not "wall lamp"
    heat = _svg_texts(report / "fig_heatmap_assembly.svg")
    assert {"wall_lamp", "desk_lamp", "flashlight"} <= set(heat) and "wall lamp" not in heat


def test_axis_scaling_and_chain_points_cut_their_intervals_too() -> None:
    from causalplan.report.scaling import scaling_points
    from causalplan.report.tables import axis_points, chain_points

    rows = [{"task": "troubleshooting", "object": "wall_lamp", "planner": "llm", "planner_label": "llm", "reward_pct": pct,
             "max_reward": 10, "basu_max_reward": 9, "steps": 3, "prompt_tokens": 5, "completion_tokens": 5,
             "planner_settings": {"llm": "x", "samples": k}, "axes": {"alpha": 0.9, "episode_index": 0}}
            for pct in (-100.0, 100.0) for k in (1, 2)]
    points = [p.reward for p in axis_points(rows, "alpha")] + [p.reward for p in chain_points(rows)]
    points += [p.reward for p in scaling_points(rows)]
    assert len(points) == 4
    for ci in points:  # unclipped: 0 ± 12.7 · 100 / √2 … far outside
        assert -100.0 <= ci.low <= ci.high <= 100.0, ci
