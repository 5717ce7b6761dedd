"""Values from the store never reach the report as markup or formulas.

SQLite keeps whatever was written into an INTEGER or REAL column, so a crafted store can hold
``<script>`` in ``seed``, ``reward`` or a step number: the HTML page escapes every value whatever
its type, the CSV files neutralise formula-like texts (and only texts), and ``report.md`` escapes
HTML and ``|`` in its cells.
"""

from __future__ import annotations

import csv
import json
import re
import sqlite3
from pathlib import Path

import pytest
from report_helpers import make_store
from test_report_html import _chromium, _run

from causalplan.report import build_report
from causalplan.report.html import _episode, render_page
from causalplan.report.tables import csv_cell, markdown_table, md_cell

SCRIPT = "<script>document.body.dataset.pwned='script'</script>"
IMG = "<img src=x onerror=\"document.body.dataset.pwned='img'\">"
ATTR = "\"><svg onload=\"document.body.dataset.pwned='attr'\">"
PAYLOADS = (SCRIPT, IMG, ATTR)
RAW = ("<script>document", "<img", "<svg onload")


def _raw_payloads(page: str) -> list[str]:
    """Pieces of a payload that appear unescaped (our own single <script> block is not one)."""
    found = [p for p in RAW if p in page]
    if page.count("<script") != 1:
        found.append(f"{page.count('<script')} <script> tags")
    return found


def _crafted_episode() -> dict[str, object]:
    """An episode whose every field, numbers included, is a payload text."""
    step = {"step": SCRIPT, "action": IMG, "kind": ATTR, "observation": SCRIPT, "reward": IMG,
            "info": {SCRIPT: IMG, "belief_before": {IMG: SCRIPT}, "belief_after": {IMG: ATTR}, "n": [SCRIPT]}}
    return {
        "object": SCRIPT, "task": IMG, "fault": ATTR, "run_index": SCRIPT, "planner_label": IMG, "reward": SCRIPT,
        "reward_pct": IMG, "steps": ATTR, "terminal": SCRIPT, "prompt_tokens": SCRIPT, "completion_tokens": IMG,
        "seed": SCRIPT, "episode_key": ATTR, "planner_settings": {SCRIPT: IMG}, "trajectory": [step, SCRIPT],
    }


def test_every_episode_field_is_escaped_whatever_its_type() -> None:
    html = _episode(_crafted_episode())
    assert not [p for p in RAW if p in html] and "<script" not in html
    assert "&lt;script&gt;document.body.dataset.pwned=&#x27;script&#x27;&lt;/script&gt;" in html  # shown, as text


def test_every_table_value_is_escaped_whatever_its_type() -> None:
    row = {k: SCRIPT for k in ("task", "planner", "objects", "reward_pct", "ci_low", "ci_high", "episodes", "object")}
    page = render_page(
        title=IMG, experiment={"config_hash": ATTR, SCRIPT: IMG}, provenance={SCRIPT: IMG}, n_episodes=SCRIPT,  # type: ignore[arg-type]
        figures=[], averages=[row], cells=[row], comparisons=[{"treatment": IMG, "p_value": SCRIPT}],
        logged=[{**_crafted_episode(), "object": "wall_lamp", "task": "assembly"}], log_note=ATTR, planners=[IMG, SCRIPT],
    )
    assert _raw_payloads(page) == []


def _craft_store(src: Path, dst: Path) -> None:
    """A copy of ``src`` whose seed, reward and step numbers / step rewards are payload texts."""
    with sqlite3.connect(src) as a, sqlite3.connect(dst) as b:
        a.backup(b)
    with sqlite3.connect(dst) as conn:
        rows = conn.execute("SELECT id, trajectory FROM episodes").fetchall()
        for i, (row_id, trajectory) in enumerate(rows):
            steps = json.loads(trajectory)
            for s in steps:
                s["step"], s["reward"] = PAYLOADS[i % 3], PAYLOADS[(i + 1) % 3]
            conn.execute("UPDATE episodes SET seed = ?, reward = ?, trajectory = ? WHERE id = ?",
                         (PAYLOADS[i % 3], PAYLOADS[(i + 2) % 3], json.dumps(steps), row_id))


@pytest.fixture(scope="module")
def crafted_report(report_store: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("crafted")
    store = folder / "crafted.sqlite"
    _craft_store(report_store, store)
    with sqlite3.connect(store) as conn:  # the payloads really are in the numeric columns
        assert conn.execute("SELECT count(*) FROM episodes WHERE typeof(seed) = 'text'").fetchone()[0] > 0
    return build_report(store, folder / "out").html


def test_a_crafted_store_puts_no_markup_into_the_page(crafted_report: Path) -> None:
    page = crafted_report.read_text(encoding="utf-8")
    assert _raw_payloads(page) == []
    assert "seed &lt;script&gt;" in page  # the crafted seed is shown as text


def test_no_injected_script_runs_in_headless_chromium(crafted_report: Path, tmp_path: Path) -> None:
    browser = _chromium()
    dom = _run(browser, tmp_path, "--dump-dom", crafted_report.resolve().as_uri())
    assert dom.returncode == 0, dom.stderr[-2000:]
    body = re.search(r"<body[^>]*>", dom.stdout)
    assert body is not None and "data-episodes=" in body.group(0)  # our script ran
    assert "pwned" not in body.group(0), body.group(0)  # none of the injected ones did
    assert "<img" not in dom.stdout and "onload=" not in dom.stdout.split("<svg", 1)[0]


LABELS = {"formula": "=HYPERLINK(\"http://x\",\"y\")|x", "script": "<script>alert(1)</script>", "at": "@SUM(1+1)",
          "minus": "-2+3", "plus": "+cmd"}


@pytest.fixture(scope="module")
def labelled_report(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("labels")
    planners = [
        {"name": "greedy", "label": LABELS["formula"]},
        {"name": "random", "label": LABELS["at"]},
        {"name": "greedy", "label": LABELS["script"], "options": {"prior": "none"}},
        {"name": "oracle", "label": LABELS["minus"]},
        {"name": "random", "label": LABELS["plus"]},
    ]
    store = make_store(folder, name="labels", objects=["wall_lamp"], planners=planners, runs=2,
                       comparisons=[[LABELS["at"], LABELS["formula"]]])
    build_report(store, folder / "out")
    return folder / "out"


def test_csv_cells_that_a_spreadsheet_would_run_are_neutralised(labelled_report: Path) -> None:
    for name in ("cells.csv", "averages.csv", "comparisons.csv"):
        with (labelled_report / name).open(encoding="utf-8", newline="") as f:
            for row in csv.reader(f):
                for cell in row:
                    if cell[:1] in ("=", "+", "@", "\t", "\r"):
                        raise AssertionError(f"{name}: formula-like cell {cell!r}")
                    if cell.startswith("-"):
                        float(cell)  # only real negative numbers may start with '-'
    with (labelled_report / "comparisons.csv").open(encoding="utf-8", newline="") as f:
        comparison = next(csv.DictReader(f))
    assert comparison["treatment"] == "'" + LABELS["at"] and comparison["baseline"] == "'" + LABELS["formula"]
    assert float(comparison["mean_diff_pp"]) < 0 and comparison["mean_diff_pp"].startswith("-")  # random loses: a number
    with (labelled_report / "cells.csv").open(encoding="utf-8", newline="") as f:
        planners = {r["planner"] for r in csv.DictReader(f)}
    assert {"'-2+3", "'+cmd", LABELS["script"]} <= planners


def test_report_md_carries_no_raw_html_and_no_stray_pipes(labelled_report: Path) -> None:
    md = (labelled_report / "report.md").read_text(encoding="utf-8")
    assert "<script>" not in md and "&lt;script&gt;alert(1)&lt;/script&gt;" in md
    assert '=HYPERLINK("http://x","y")\\|x' in md
    columns = 0
    for line in md.splitlines():  # every row of a table has as many (unescaped) cells as its header
        if not line.startswith("|"):
            columns = 0
            continue
        cells = len(re.split(r"(?<!\\)\|", line)) - 2
        columns = columns or cells
        assert cells == columns, line


def test_cell_helpers() -> None:
    assert [csv_cell(v) for v in ("=1+1", "+1", "-x", "@a", "\tx", "\rx", "ok", -3, -2.5, None)] == [
        "'=1+1", "'+1", "'-x", "'@a", "'\tx", "'\rx", "ok", -3, -2.5, None]
    assert md_cell("a|b<i>\nc") == "a\\|b&lt;i&gt; c"
    assert markdown_table(["<h>"], [["x|y"]]) == "| &lt;h&gt; |\n|---|\n| x\\|y |\n"
