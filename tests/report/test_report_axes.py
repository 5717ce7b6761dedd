"""The report's grid-axes section (issue 10): drawn when the store has the axes, absent otherwise."""

from __future__ import annotations

from pathlib import Path

import pytest
from report_helpers import make_store

from causalplan.objects.basu2025 import data_dir
from causalplan.report import build_report


def _has_data() -> bool:
    try:
        data_dir()
    except Exception:
        return False
    return True


@pytest.mark.skipif(not _has_data(), reason="Basu et al.'s files (../shared/basu2025) are not here")
def test_axis_figures_exist_when_the_store_has_the_axes(tmp_path: Path) -> None:
    store = make_store(
        tmp_path / "axes", name="axes", objects=["wall_lamp"], runs=2, causal_model=["expert", "none", "crowd:3"],
        alpha=[0.7, 0.9],
        planners=[{"name": "greedy"}, {"name": "greedy", "label": "evolving", "options": {"evolve": True}}, {"name": "random"}],
        comparisons=None,
    )
    result = build_report(store, tmp_path / "out")
    html = result.html.read_text(encoding="utf-8")
    for stem in ("fig_participants_assembly", "fig_alpha_troubleshooting", "fig_evolve_troubleshooting"):
        assert (tmp_path / "out" / f"{stem}.svg").is_file()
        assert f'<figure class="plot axis" id="{stem}"><svg' in html
    assert 'id="causal-models"' in html and "crowd mean %" in html
    table = (tmp_path / "out" / "causal_models.csv").read_text(encoding="utf-8").splitlines()
    assert table[0].startswith("task,object,planner,expert,crowd_participants,crowd_mean,crowd_se")
    assert any(",greedy α=0.9,".replace(",", ",") in line and ",3," in line for line in table)
    assert "## Per causal model" in (tmp_path / "out" / "report.md").read_text(encoding="utf-8")


def test_no_axis_section_without_axes(report_store: Path, tmp_path: Path) -> None:
    html = build_report(report_store, tmp_path / "out").html.read_text(encoding="utf-8")
    assert 'id="axes-section"' not in html and not list((tmp_path / "out").glob("fig_alpha_*"))
