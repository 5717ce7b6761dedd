"""The report's LLM spend: requests, paid and cached tokens, USD per planner × model from the episodes' calls, USD
per episode and per solved episode, and the plan's estimate beside what the store's spend table says was paid."""

from __future__ import annotations

import csv
import json
import sqlite3
from pathlib import Path

import yaml

from causalplan.experiments import Store, load_config, run_experiment
from causalplan.experiments.plan import plan_experiment
from causalplan.llm.meter import PaidRequest
from causalplan.report import build_report
from causalplan.report.spend import spend_rows


def _answer(part: str) -> str:
    return json.dumps({"reasoning": "r", "next_step": {"action": "Replace", "parts": [part]}})


#: Step 1 paid (3 attempts, one a 429), step 2 answered by the cache (its cost is not paid), then unparseable answers.
SCRIPT = [_answer("Cord"), _answer("Lightbulb"), *["no idea"] * 8]
#: What the calls of steps 1 and 2 are made to say after the run (a scripted backend's answers are paid, free and
#: never hits: the spend meter sets that), as a paid API call and a cache hit would.
CALLS = [
    {"prompt_tokens": 100, "completion_tokens": 10, "cached_prompt_tokens": 40, "cost_usd": 0.01, "attempts": 3,
     "rate_limited": 1, "cache_hit": False},
    {"prompt_tokens": 120, "completion_tokens": 12, "cost_usd": 0.02, "cache_hit": True},
]


def _store(tmp_path: Path) -> tuple[Path, Path]:
    (tmp_path / "answers.json").write_text(json.dumps(SCRIPT), encoding="utf-8")
    config = tmp_path / "spend.yaml"
    config.write_text(yaml.safe_dump({
        "name": "spend", "objects": ["wall_lamp"], "tasks": ["troubleshooting"], "runs": 1, "seed": 1,
        "planners": [{"name": "llm", "options": {"llm": f"scripted:{tmp_path / 'answers.json'}"}}, {"name": "random"}],
    }), encoding="utf-8")
    store = tmp_path / "spend.sqlite"
    run_experiment(load_config(config), store, workers=1, progress=False)
    with sqlite3.connect(store) as db:
        for key, trajectory in db.execute("SELECT episode_key, trajectory FROM episodes WHERE planner = 'llm'").fetchall():
            steps = json.loads(trajectory)
            for step, update in zip(steps, CALLS, strict=False):
                step["info"]["llm"].update(update)
            calls = [step["info"]["llm"] for step in steps]
            db.execute("UPDATE episodes SET trajectory = ?, prompt_tokens = ?, completion_tokens = ? WHERE episode_key = ?",
                       (json.dumps(steps), sum(c["prompt_tokens"] for c in calls),
                        sum(c["completion_tokens"] for c in calls), key))
    return config, store


def test_spend_per_planner_and_model_from_the_episodes(tmp_path: Path) -> None:
    _, store = _store(tmp_path)
    records = [r for r in Store(store).records("spend") if r.planner == "llm"]
    # faults Lightbulb (solved at step 2), Lightbulb-Cord (never: 10 steps), Cord (solved at step 1)
    assert sorted((r.fault, r.n_steps, r.terminal) for r in records) == [
        ("Cord", 1, True), ("Lightbulb", 2, True), ("Lightbulb-Cord", 10, False)]
    (row,) = spend_rows(records)
    d = row.as_dict()
    assert (d["planner"], d["llm"], d["episodes"], d["solved"]) == ("llm", "scripted:answers.json", 3, 2)
    assert (d["requests"], d["paid"], d["cached"]) == (13, 11, 2)
    assert (d["paid_prompt_tokens"], d["paid_cached_prompt_tokens"], d["paid_completion_tokens"]) == (300, 120, 30)
    assert d["cached_tokens"] == 2 * 132
    assert (d["retries"], d["rate_limited"]) == (6, 3)
    assert d["cost_usd"] == 0.03  # three paid step-1 calls; the hits' recorded cost is not paid; the rest free
    assert d["usd_per_episode"] == 0.01 and d["usd_per_solved"] == 0.015


def test_the_report_shows_spend_and_the_plan_beside_what_was_paid(tmp_path: Path) -> None:
    config, store = _store(tmp_path)
    exp = load_config(config)
    st = Store(store)
    plan = plan_experiment(exp, tmp_path / "empty.sqlite")  # the plan a run would have started from
    st.add_plan(exp.name, exp.config_hash, plan.to_json())
    st.add_spend(exp.name, [PaidRequest("k1", "scripted", "answers.json", None, 100, 40, 10, 0, 0.01, False),
                            PaidRequest("k2", "scripted", "answers.json", None, 100, 0, 10, 0, 0.02, False)])
    paid = st.spend(exp.name)  # the run's own scripted calls (paid, free) and the two added
    result = build_report(store, tmp_path / "rep")
    md = (tmp_path / "rep" / "report.md").read_text(encoding="utf-8")
    assert "## LLM requests and spend" in md
    assert "| llm | scripted:answers.json | 3 | 2 | 13 | 11 | 2 |" in md
    planned = plan.models[0].figures
    assert (f"| scripted:answers.json | {round(planned.calls_paid_expected):,} ({planned.calls_paid_worst:,}) | "
            f"{paid.calls} | " in md) and paid.calls == 13 + 2
    # tokens paid, USD planned (the backend is free), USD paid
    assert f"| {paid.tokens:,} | $0.0000 ($0.0000) | $0.0300 |" in md
    with open(tmp_path / "rep" / "spend.csv", encoding="utf-8") as fh:
        (row,) = list(csv.DictReader(fh))
    assert row["cost_usd"] == "0.03" and row["usd_per_solved"] == "0.015"
    html = result.html.read_text(encoding="utf-8")
    assert 'id="spend-section"' in html and "Planned and paid" in html


def test_no_spend_section_without_llm_episodes(tmp_path: Path) -> None:
    config = tmp_path / "c.yaml"
    config.write_text(yaml.safe_dump({"name": "c", "objects": ["wall_lamp"], "tasks": ["assembly"], "runs": 1,
                                      "planners": [{"name": "random"}]}), encoding="utf-8")
    run_experiment(load_config(config), tmp_path / "c.sqlite", workers=1, progress=False)
    result = build_report(tmp_path / "c.sqlite", tmp_path / "rep")
    assert "LLM requests and spend" not in (tmp_path / "rep" / "report.md").read_text(encoding="utf-8")
    assert 'id="spend-section"' not in result.html.read_text(encoding="utf-8")
    assert not (tmp_path / "rep" / "spend.csv").exists()
