"""CSV cells are neutralised after leading whitespace: a spreadsheet trims it, so a label
`` =HYPERLINK("http://y")`` is a formula too and gets the leading ``'`` in cells.csv and averages.csv."""

from __future__ import annotations

import csv
from pathlib import Path

from report_helpers import make_store

from causalplan.report import build_report
from causalplan.report.tables import csv_cell

LABEL = ' =HYPERLINK("http://y")'


def test_leading_whitespace_does_not_hide_a_formula() -> None:
    for text in (" =1+1", "\t =1", "  +cmd", "\u00a0@SUM(A1)", " -x", "\n=1"):
        assert csv_cell(text) == "'" + text
    assert csv_cell(" plain") == " plain" and csv_cell(-2.5) == -2.5


def test_a_label_with_a_leading_space_reaches_the_csv_files_neutralised(tmp_path: Path) -> None:
    store = make_store(tmp_path, objects=["wall_lamp"], tasks=["troubleshooting"], runs=1, comparisons=None,
                       planners=[{"name": "greedy", "label": LABEL}, {"name": "random"}])
    build_report(store, tmp_path / "out")
    for name in ("cells.csv", "averages.csv"):
        with (tmp_path / "out" / name).open(encoding="utf-8", newline="") as f:
            planners = {row["planner"] for row in csv.DictReader(f)}
        assert "'" + LABEL in planners and LABEL not in planners, (name, planners)
