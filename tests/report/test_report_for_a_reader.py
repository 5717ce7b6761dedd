"""The report as a paper's reviewer reads it, on a phone (390 × 844) and a desktop window (1280 × 800) in
headless Chromium: no interval where none exists (n = 1, or no spread) and one definition of a cell's
interval, differences in percentage points with a relative change only over a positive baseline, tests
from too few pairs marked, legible text (figures never below 9 px, heat-map values that contrast with
their cells, every table value on the screen), the project's own docs cited, and the assistant's
unfinished sessions left out. Screenshots are kept as test artefacts (:func:`browser_helpers.artefacts`)."""

from __future__ import annotations

import csv
import io
import json
import math
import re
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
import yaml

from browser_helpers import SCREENS, artefacts, chromium, contrast, no_overflow, screen, whole_page_shot
from causalplan.experiments import load_config, run_experiment
from causalplan.report import build_report
from causalplan.report.stats import MIN_PAIRS, MeanCI, mean_ci, mean_of_means_ci, t_ppf
from causalplan.report.tables import averages, compare, summarize

FIXTURES = Path(__file__).resolve().parents[1] / "fixtures"


def _csv(path: Path) -> list[dict[str, str]]:
    return list(csv.DictReader(io.StringIO(path.read_text(encoding="utf-8"))))


@pytest.fixture(scope="module")
def reader_report(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A small grid like the quick preset's: two objects, both tasks, one run (assembly cells of one
    episode), two fault locations; scripted LLM planners (the llm baseline scores below 0) and greedy."""
    folder = tmp_path_factory.mktemp("reader")
    answers = folder / "answers.json"
    texts = [a["text"] for a in json.loads((FIXTURES / "failure_answers.json").read_text(encoding="utf-8"))["llm"]]
    answers.write_text(json.dumps(texts), encoding="utf-8")
    config = {"name": "reader", "objects": ["wall_lamp", "flashlight"], "tasks": ["assembly", "troubleshooting"],
              "runs": 1, "seed": 1, "faults": 2,
              "planners": [{"name": "llm", "options": {"llm": f"scripted:{answers}"}},
                           {"name": "llm+hcm", "options": {"llm": f"scripted:{answers}"}},
                           {"name": "greedy"}, {"name": "greedy", "label": "greedy, no prior", "options": {"prior": "none"}}],
              "comparisons": [["llm+hcm", "llm"], ["greedy", "greedy, no prior"]]}
    path = folder / "reader.yaml"
    path.write_text(yaml.safe_dump(config), encoding="utf-8")
    store = folder / "reader.sqlite"
    run_experiment(load_config(path), store, workers=1, progress=False)
    out = folder / "out"
    build_report(store, out)
    return out


@pytest.fixture
def browser(tmp_path: Path) -> Iterator[Any]:
    with chromium(tmp_path / "profile") as driver:
        yield driver


# ----- the numbers ------------------------------------------------------------------------------------
def test_no_interval_where_none_exists_and_one_definition_per_cell() -> None:
    # two objects scoring 100 and 30, each the same every time: it was printed [65.0, 65.0]
    flat = mean_of_means_ci([mean_ci([100.0, 100.0]), mean_ci([30.0, 30.0])])
    assert flat.mean == 65.0 and math.isnan(flat.low) and flat.missing == "no spread"
    one = mean_of_means_ci([mean_ci([100.0]), mean_ci([30.0])])  # one episode each: n too small
    assert math.isnan(one.low) and one.missing == "n too small"
    # an average over one object is that object's interval (it was m ± 1.96 se beside the cell's t interval)
    cell = mean_ci([40.0, 100.0, 70.0])
    assert mean_of_means_ci([cell]) == MeanCI(3, cell.mean, cell.low, cell.high, cell.se)
    # hand-worked Welch–Satterthwaite: (1, 2, 3) and (10, 14): se² 1/3 and 4, ν = (13/3)² / ((1/3)²/2 + 16/1)
    both = mean_of_means_ci([mean_ci([1.0, 2.0, 3.0]), mean_ci([10.0, 14.0])])
    nu = (13 / 3) ** 2 / ((1 / 3) ** 2 / 2 + 16.0)
    half = t_ppf(0.975, nu) * math.sqrt(13 / 3) / 2
    assert both.mean == 7.0 and both.low == pytest.approx(7.0 - half) and both.high == pytest.approx(7.0 + half)
    rows = [{"planner_label": "p", "object": "wall_lamp", "task": "troubleshooting", "reward_pct": v, "basu_reward_pct": v,
             "terminal": True, "steps": 1, "prompt_tokens": 0, "completion_tokens": 0, "max_reward": 10,
             "basu_max_reward": 9} for v in (40.0, 100.0, 70.0)]
    (avg,), (c,) = averages(summarize(rows)), summarize(rows)
    assert (avg.low, avg.high) == (c.reward.low, c.reward.high)  # the table's two rows of one cell agree


def _pairs(treatment: list[float], baseline: list[float]) -> list[dict[str, Any]]:
    return [{"planner_label": label, "object": "wall_lamp", "task": "troubleshooting", "fault": f"f{i}", "run_index": 0,
             "reward_pct": v} for label, values in (("t", treatment), ("b", baseline)) for i, v in enumerate(values)]


def test_differences_are_points_and_a_relative_change_needs_a_positive_baseline() -> None:
    (few,) = compare(_pairs([100.0, 100.0], [-75.0, -85.7]), "t", "b")  # it said "+224 %" over −80.4 %
    assert few.diff_mean == pytest.approx(180.35) and math.isnan(few.relative_pct)
    assert math.isnan(few.diff_low) and math.isnan(few.diff_high)  # no bootstrap interval from 2 pairs
    assert "too few pairs (2 < 6)" in few.notes and "p cannot be below 0.05" in few.notes and "baseline" in few.notes
    treatment, baseline = [60.0, 70.0, 80.0, 90.0, 75.0, 85.0, 65.0], [50.0, 52.0, 61.0, 70.0, 58.0, 66.0, 49.0]
    (enough,) = compare(_pairs(treatment, baseline), "t", "b")
    assert len(treatment) > MIN_PAIRS and not enough.notes
    assert enough.diff_low <= enough.diff_mean <= enough.diff_high and enough.p_value < 0.05
    assert enough.relative_pct == pytest.approx(100 * (sum(treatment) - sum(baseline)) / sum(baseline))


def test_the_report_says_why_a_number_is_missing(reader_report: Path) -> None:
    comps = {(r["treatment"], r["task"]): r for r in _csv(reader_report / "comparisons.csv")}
    llm = comps[("llm+hcm", "troubleshooting")]
    assert float(llm["baseline_pct"]) < 0 and llm["relative_improvement_pct"] == ""
    assert int(llm["pairs"]) < MIN_PAIRS and llm["diff_ci_low"] == "" and "too few pairs" in llm.get("notes", "")
    md = (reader_report / "report.md").read_text(encoding="utf-8")
    assert "– (baseline ≤ 0)" in md and "‡" in md and "– (too few pairs)" in md
    averages_rows = _csv(reader_report / "averages.csv")
    assembly = [r for r in averages_rows if r["task"] == "assembly"]
    assert assembly and all(r["ci_low"] == "" and r.get("ci_missing") == "n too small" for r in assembly)
    assert "– (n too small)" in md


def test_no_error_bar_without_an_interval_and_the_docs_cited(reader_report: Path) -> None:
    averages_rows = _csv(reader_report / "averages.csv")
    page = (reader_report / "report.html").read_text(encoding="utf-8")
    assert "DESIGN \u00a7" not in page and "docs/design.md#paper-reward" in page  # the project's own docs
    # no error bar is drawn where there is no interval (it drew a flat cap at n = 1)
    for task in ("assembly", "troubleshooting"):
        svg = (reader_report / f"fig_average_{task}.svg").read_text(encoding="utf-8")
        bars = re.findall(r'<g id="LineCollection_\d+">(.*?)</g>', svg, re.S)
        drawn = sum(b.count("<path") for b in bars)
        assert drawn == sum(1 for r in averages_rows if r["task"] == task and r["ci_low"] != ""), task
    assert "no CI: n too small" in (reader_report / "fig_average_assembly.svg").read_text(encoding="utf-8")


# ----- what a reader sees -------------------------------------------------------------------------------
SIZES = """
  const out = [];
  document.querySelectorAll('figure svg text').forEach(t => {
    const m = t.getScreenCTM(); if (!m || !t.textContent.trim()) return;
    out.push([t.closest('figure').id, t.textContent, parseFloat(getComputedStyle(t).fontSize) * Math.hypot(m.a, m.b)]);
  });
  return out;"""

CELLS = """
  const w = window.innerWidth, out = [];
  document.querySelectorAll('table.data td').forEach(td => {
    const r = td.getBoundingClientRect(), box = td.closest('.scroll');
    const scrolls = !!box && getComputedStyle(box).overflowX === 'auto' && box.scrollWidth > box.clientWidth;
    out.push([td.closest('table').id, td.dataset.label || '', td.innerText.trim(), r.left, r.right, r.width > 0,
              scrolls]);
  });
  return [w, out];"""

#: The heat maps' value texts: the text's colour and a point of its cell beside it (page coordinates).
HEAT = """
  const out = [];
  document.querySelectorAll('figure[id^="fig_heatmap"] svg text').forEach(t => {
    if (!/^-?\\d+\\.\\d$/.test(t.textContent.trim())) return;
    const r = t.getBoundingClientRect(), box = t.closest('.figscroll').getBoundingClientRect();
    const x = r.left - 4, y = r.top + r.height / 2;
    if (x < box.left || x > box.right) return;  // scrolled out of its box (a phone): not on the screen
    out.push([t.textContent, getComputedStyle(t).fill, x + window.scrollX, y + window.scrollY]);
  });
  return out;"""


def _open(d: Any, report: Path, where: str) -> None:
    """The report on screen ``where``, once its script has run."""
    import time

    screen(d, where)
    d.get((report / "report.html").resolve().as_uri())
    deadline = time.monotonic() + 60
    while d.execute_script("return document.body && document.body.dataset.figuresRendered") is None:
        assert time.monotonic() < deadline, "the page never finished loading"
        time.sleep(0.1)
    no_overflow(d)


@pytest.mark.parametrize("where", list(SCREENS))
def test_every_figures_text_is_at_least_9_px(where: str, reader_report: Path, browser: Any) -> None:
    """It was ~4 px at 390 (every figure shrank to the screen)."""
    _open(browser, reader_report, where)
    sizes = browser.execute_script(SIZES)
    small = [s for s in sizes if s[2] < 9.0 - 0.05]
    assert len({s[0] for s in sizes}) >= 5 and not small, small[:5]
    assert browser.save_screenshot(str(artefacts(f"report-figures-{where}") / "first-screen.png"))


@pytest.mark.parametrize("where", list(SCREENS))
def test_every_table_value_is_on_the_screen(where: str, reader_report: Path, browser: Any) -> None:
    """At 390 the tables showed only their label columns. On a phone each row is a block of "column: value"
    lines; on a desktop the headline and the cells fit, and a table wider than the page (the failure
    classes) scrolls in its own box."""
    _open(browser, reader_report, where)
    width, cells = browser.execute_script(CELLS)
    assert {c[0] for c in cells} >= {"comparisons", "averages-table", "cells-table", "failure-table"}
    off = [c for c in cells if c[5] and (c[3] < -0.5 or c[4] > width + 0.5)]
    if where == "phone":
        assert not off, off[:5]
        assert all(c[1] for c in cells if c[5]), [c for c in cells if not c[1]][:3]
    else:
        # the headline and the cells fit; a wider table (the failure classes, the LLM spend) scrolls in its own box
        assert not [c for c in off if c[0] in ("comparisons", "averages-table", "cells-table") or not c[6]], off[:5]
    whole_page_shot(browser, where, artefacts(f"report-tables-{where}") / "report.png", limit=9000)


@pytest.mark.parametrize("where", list(SCREENS))
def test_heat_map_values_contrast_with_their_cells(where: str, reader_report: Path, browser: Any) -> None:
    """Black ~7 px values on dark cells (about 1.5:1 on the darkest): now black or white, whichever contrasts more."""
    from PIL import Image

    _open(browser, reader_report, where)
    height = min(9000, int(browser.execute_script("return document.documentElement.scrollHeight")))
    screen(browser, where, height)  # the whole page on the screen: its pixels are in one screenshot
    heat = browser.execute_script(HEAT)
    path = artefacts(f"report-heat-maps-{where}") / "report.png"
    assert browser.save_screenshot(str(path))
    image = Image.open(path).convert("RGB")
    assert len(heat) >= 8, heat
    for text, fill, x, y in heat:
        rgb = tuple(int(v) for v in re.findall(r"\d+", fill)[:3])
        cell = image.getpixel((int(x), int(y)))
        assert contrast(rgb, cell) >= 4.5, (text, fill, cell)  # WCAG AA for normal text


def test_unfinished_assistant_sessions_are_left_out_and_counted(tmp_path: Path) -> None:
    from causalplan.assist import AssistStore, create_session
    from causalplan.cli.experiment_cmd import assist_sessions

    store = AssistStore(tmp_path / "a.sqlite")
    for answers in ("ny", "nny"):
        session = create_session(store, "wall_lamp", "troubleshooting", "greedy", seed=1)
        for key in answers:
            session.suggest()
            session.answer(key)
    create_session(store, "wall_lamp", "troubleshooting", "greedy", seed=1).suggest()  # started, never answered
    result = build_report(tmp_path / "a.sqlite", tmp_path / "out", sessions=assist_sessions)
    (cell,) = result.cells
    assert cell["episodes"] == 2 and cell["reward_pct"] == pytest.approx((90.0 + 80.0) / 2)  # not (90 + 80 + 0) / 3
    assert "1 unfinished session is left out" in result.html.read_text(encoding="utf-8")
    assert "1 unfinished session is left out" in (tmp_path / "out" / "report.md").read_text(encoding="utf-8")
