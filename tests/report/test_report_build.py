"""Reports from the store only: tables, figures, headline comparison."""

from __future__ import annotations

import csv
import xml.etree.ElementTree as ET
from pathlib import Path

import matplotlib.image as mpimg
import pytest

from causalplan.errors import ConfigError
from causalplan.experiments import Store
from causalplan.report import build_report
from causalplan.report.tables import default_comparisons


def _csv(path: Path) -> list[dict[str, str]]:
    with path.open(encoding="utf-8") as f:
        return list(csv.DictReader(f))


def test_tables(report_store: Path, tmp_path: Path) -> None:
    result = build_report(report_store, tmp_path / "out")
    cells = _csv(tmp_path / "out" / "cells.csv")
    assert len(cells) == 3 * 2 * 4  # objects × tasks × planners
    oracle = [r for r in cells if r["planner"] == "oracle"]
    assert all(float(r["reward_pct"]) == 100.0 and float(r["success_rate"]) == 1.0 for r in oracle)
    wall = next(r for r in cells if (r["object"], r["task"], r["planner"]) == ("wall_lamp", "troubleshooting", "random"))
    assert wall["episodes"] == "9" and float(wall["ci_low"]) <= float(wall["reward_pct"]) <= float(wall["ci_high"])
    # the mean matches the stored rows
    rows = [e for e in Store(report_store).episodes("rep", with_trajectory=False)
            if (e["object"], e["task"], e["planner_label"]) == ("wall_lamp", "troubleshooting", "random")]
    assert float(wall["reward_pct"]) == pytest.approx(sum(e["reward_pct"] for e in rows) / len(rows), abs=1e-3)
    avgs = _csv(tmp_path / "out" / "averages.csv")
    assert {r["planner"] for r in avgs} == {"greedy+hcm", "greedy", "random", "oracle"}
    md = (tmp_path / "out" / "report.md").read_text()
    assert "| greedy+hcm vs greedy | troubleshooting |" in md and "## Average over objects" in md
    assert result.html.exists()


def test_headline_comparison_is_paired(report_store: Path, tmp_path: Path) -> None:
    result = build_report(report_store, tmp_path / "out")
    comps = {r["task"]: r for r in result.comparisons}
    assert set(comps) == {"assembly", "troubleshooting", "all"}
    t = comps["troubleshooting"]
    assert t["pairs"] == (3 + 6 + 7) * 3  # faults × runs
    assert t["wins"] + t["ties"] + t["losses"] == t["pairs"]
    assert t["mean_diff_pp"] > 0 and t["diff_ci_low"] <= t["mean_diff_pp"] <= t["diff_ci_high"]
    assert 0 <= t["p_value"] < 0.05  # the expert prior helps greedy a lot
    assert t["relative_improvement_pct"] == pytest.approx(
        100 * (t["treatment_pct"] - t["baseline_pct"]) / abs(t["baseline_pct"]), abs=0.01)


def test_figures_are_png_and_svg(report_store: Path, tmp_path: Path) -> None:
    build_report(report_store, tmp_path / "out")
    for kind in ("average", "heatmap"):
        for task in ("assembly", "troubleshooting"):
            png = mpimg.imread(tmp_path / "out" / f"fig_{kind}_{task}.png")
            assert png.shape[0] > 100 and png.shape[1] > 100 and png.std() > 0.05
            root = ET.parse(tmp_path / "out" / f"fig_{kind}_{task}.svg").getroot()
            assert root.tag.endswith("svg")
    svg = (tmp_path / "out" / "fig_heatmap_troubleshooting.svg").read_text()
    assert "wall_lamp" in svg and "greedy+hcm" in svg  # text kept as text (svg.fonttype none), names as the tables write them


def test_report_is_reproducible_from_the_store(report_store: Path, tmp_path: Path) -> None:
    build_report(report_store, tmp_path / "a")
    build_report(report_store, tmp_path / "b")
    for name in ("cells.csv", "averages.csv", "comparisons.csv", "report.md", "fig_heatmap_assembly.svg"):
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes(), name


def test_default_comparisons_pair_hcm_variants() -> None:
    planners = [
        {"name": "pomcp", "label": "pomcp", "options": {"simulations": 64}},
        {"name": "pomcp+hcm", "label": "pomcp+hcm", "options": {"simulations": 64, "alpha": 0.9}},
        {"name": "llm", "label": "llm (a)", "options": {"llm": "a"}},
        {"name": "llm", "label": "llm (b)", "options": {"llm": "b"}},
        {"name": "llm+hcm", "label": "llm+hcm (b)", "options": {"llm": "b", "beta": 0.7}},
    ]
    assert default_comparisons(planners) == [("pomcp+hcm", "pomcp"), ("llm+hcm (b)", "llm (b)")]


def test_errors(tmp_path: Path, report_store: Path) -> None:
    with pytest.raises(ConfigError, match="no such results store"):
        build_report(tmp_path / "missing.sqlite", tmp_path / "o")
    with pytest.raises(ConfigError, match="has no experiment 'nope'"):
        build_report(report_store, tmp_path / "o", experiment="nope")
    empty = Store(tmp_path / "empty.sqlite")
    empty.close()
    with pytest.raises(ConfigError, match="holds no experiment"):
        build_report(tmp_path / "empty.sqlite", tmp_path / "o")


def test_cli_report(report_store: Path, tmp_path: Path) -> None:
    import subprocess
    import sys

    out = tmp_path / "cli-report"
    proc = subprocess.run([sys.executable, "-m", "causalplan", "report", str(report_store), "--out", str(out)],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert f"open {out / 'report.html'}" in proc.stdout
    assert (out / "fig_average_troubleshooting.svg").exists()
