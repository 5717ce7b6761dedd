"""The report's grid-axes section (issue 10): drawn when the store has the axes, absent otherwise."""

from __future__ import annotations

import json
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
    script = tmp_path / "answers.json"
    script.write_text(json.dumps(['{"next_step": {"action": "Replace", "parts": ["Cord"]}}'] * 12), encoding="utf-8")
    store = make_store(
        tmp_path / "axes", name="axes", objects=["wall_lamp"], runs=2, causal_model=["expert", "none", "crowd:3"],
        alpha=[0.7, 0.9], beta=[0.3, 0.7],
        planners=[{"name": "greedy"}, {"name": "greedy", "label": "evolving", "options": {"evolve": True}}, {"name": "random"},
                  {"name": "llm+hcm", "options": {"llm": f"scripted:{script}"}}],
        comparisons=None,
    )
    result = build_report(store, tmp_path / "out")
    html = result.html.read_text(encoding="utf-8")
    for stem in ("fig_participants_assembly", "fig_alpha_troubleshooting", "fig_evolve_troubleshooting",
                 "fig_alpha_beta_assembly", "fig_alpha_beta_troubleshooting"):
        assert (tmp_path / "out" / f"{stem}.svg").is_file()
        assert f'<figure class="plot axis" id="{stem}"><svg' in html
    assert 'id="causal-models"' in html and "crowd mean %" in html
    table = (tmp_path / "out" / "causal_models.csv").read_text(encoding="utf-8").splitlines()
    assert table[0].startswith("task,object,planner,expert,crowd_participants,crowd_mean,crowd_se")
    assert any(",greedy α=0.9," in line and ",3," in line for line in table)  # 3 participants beside the expert
    best = (tmp_path / "out" / "alpha_beta_best.csv").read_text(encoding="utf-8").splitlines()
    assert len(best) == 3 and best[1].startswith("assembly,llm+hcm,")
    assert 'id="best-cells"' in html
    assert "## Per causal model" in (tmp_path / "out" / "report.md").read_text(encoding="utf-8")


def test_no_axis_section_without_axes(report_store: Path, tmp_path: Path) -> None:
    html = build_report(report_store, tmp_path / "out").html.read_text(encoding="utf-8")
    assert 'id="axes-section"' not in html and not list((tmp_path / "out").glob("fig_alpha_*"))


def test_the_headline_pairs_each_causal_model_with_the_baseline_episode() -> None:
    from causalplan.report.tables import compare

    def row(label: str, model: str, run: int, reward: float) -> dict:
        return {"planner_label": label, "object": "wall_lamp", "task": "assembly", "fault": None, "run_index": run,
                "reward_pct": reward, "axes": {"causal_model": model}}

    rows = [row("pomcp", "expert", r, 50.0) for r in range(3)]
    rows += [row("pomcp+hcm", m, r, 50.0 + 10 * k) for r in range(3) for k, m in enumerate(["expert", "crowd#1", "crowd#2"])]
    (c,) = compare(rows, "pomcp+hcm", "pomcp")
    assert c.pairs == 9 and c.diff_mean == 10.0  # every model's episode against the one baseline episode of its cell
    same = rows + [row("pomcp", m, r, 50.0) for r in range(3) for m in ["crowd#1", "crowd#2"]]
    (c,) = compare(same, "pomcp+hcm", "pomcp")
    assert c.pairs == 9  # both sides have every model: pairs of equal models
