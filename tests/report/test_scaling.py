"""The preset ``scaling`` and the report's reward-vs-k figure, with a scripted backend."""

from __future__ import annotations

import json

import yaml

from causalplan.experiments import Store, expand, load_config, preset_path, run_experiment
from causalplan.report import build_report
from causalplan.report.scaling import scaling_points

ANSWER = json.dumps({"reasoning": "r", "next_step": {"action": "Replace", "parts": ["Lightbulb"]}})


def test_the_scaling_preset_covers_k_and_every_rule():
    exp = load_config("scaling")
    options = [p.options for p in exp.planners]
    assert {o["samples"] for o in options} == {1, 2, 4, 8}
    assert {o["selection"] for o in options} == {"first", "vote", "hcm", "logprob"}
    assert {o["llm"] for o in options} == {"smollm2"} and {o["temperature"] for o in options} == {0.7}
    assert {p.name for p in exp.planners} == {"llm", "llm+hcm"}
    assert {o.name for o in exp.objects} == {"wall_lamp", "desk_lamp", "flashlight", "kerosene_lamp"}
    assert len({p.label for p in exp.planners}) == len(exp.planners) == 28
    assert len(expand(exp)) > 0


def test_a_scripted_scaling_grid_runs_resumes_and_is_reported(tmp_path):
    raw = yaml.safe_load(preset_path("scaling").read_text(encoding="utf-8"))
    answers = tmp_path / "answers.json"
    answers.write_text(json.dumps([ANSWER] * 12), encoding="utf-8")
    for p in raw["planners"]:
        p["options"] = {k: v for k, v in p["options"].items() if k != "llm"} | {"llm": f"scripted:{answers}"}
    raw["planners"] = [p for p in raw["planners"] if p["name"] == "llm" and p["options"]["samples"] in (1, 2)]
    raw.update(objects=["wall_lamp"], tasks=["troubleshooting"], runs=1, faults=1, comparisons=None)
    config = tmp_path / "scaling.yaml"
    config.write_text(yaml.safe_dump(raw), encoding="utf-8")
    store = tmp_path / "s.sqlite"
    first = run_experiment(load_config(config), store, workers=1, progress=False)
    again = run_experiment(load_config(config), store, workers=1, progress=False)
    assert first.played > 0 and again.played == 0  # resumed: nothing left to play
    with Store(store) as st:
        rows = st.episodes(with_trajectory=False)
    points = scaling_points(rows)
    assert {(p.selection, p.k) for p in points} >= {("first", 1), ("first", 2), ("vote", 1), ("vote", 2), ("hcm", 2)}
    assert all(p.tokens_per_step == 0 for p in points)  # scripted answers cost no tokens
    result = build_report(store, tmp_path / "out")
    assert (tmp_path / "out" / "fig_scaling_troubleshooting.svg").is_file()
    assert 'id="fig_scaling_troubleshooting"' in result.html.read_text(encoding="utf-8")
