"""Every LLM answer gets a failure class at parse time; the classes are counted."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from causalplan import load_object, make_planner, run_episode, troubleshooting_problem
from causalplan.cli import app
from causalplan.llm import LLMResponse, ScriptedBackend
from causalplan.llm.parsing import FailureClass, failure_class
from causalplan.planners.record import EpisodeRecord, HybridLog, LLMCall
from causalplan.report import build_report
from causalplan.report.failures import episode_failures, failures_text, summarize_failures
from causalplan.report.stats import wilson_ci

FIXTURE = json.loads((Path(__file__).resolve().parents[1] / "fixtures" / "failure_answers.json").read_text(encoding="utf-8"))


def scripted(answers):
    return ScriptedBackend([LLMResponse(text=a["text"], finish_reason=a.get("finish_reason", "stop")) for a in answers])


@pytest.fixture(scope="module")
def problem():
    return troubleshooting_problem(load_object(FIXTURE["object"]), FIXTURE["fault"])


def test_the_fixture_covers_every_class():
    named = {a["class"] for a in FIXTURE["llm"]} | {a["class"] for e in FIXTURE["hybrid"] for a in e["answers"]}
    assert named == {str(c) for c in FailureClass}


def test_llm_episode_classes_match_the_fixture(problem):
    result = run_episode(problem, make_planner("llm", llm=scripted(FIXTURE["llm"])), seed=0)
    assert [s.info.llm.failure for s in result.steps] == [a["class"] for a in FIXTURE["llm"]]
    assert result.steps[3].info.llm.reasoning == "The socket may be broken."  # the reason text is kept
    f = episode_failures(result)
    assert f is not None
    assert f.first_valid_step == 8 and f.longest_repeat_run == 1 and f.useful_steps == 2


@pytest.mark.parametrize("episode", FIXTURE["hybrid"], ids=lambda e: f"alpha={e['alpha']}")
def test_hybrid_classes_agree_with_the_cases(episode):
    problem = troubleshooting_problem(load_object(FIXTURE["object"]), episode["fault"])
    answers = episode["answers"]
    planner = make_planner("llm+hcm", llm=scripted(answers), alpha=episode["alpha"], beta=0.7, tie_break="first")
    result = run_episode(problem, planner, seed=0)
    assert result.terminal
    assert [s.info.case for s in result.steps] == [a["case"] for a in answers]
    assert [s.info.llm.failure for s in result.steps] == [a["class"] for a in answers]
    for s in result.steps:  # the rule, for any hybrid step
        cls, case = s.info.llm.failure, s.info.case
        if case == 1:
            assert cls not in ("ok-new", "ok-but-overridden")
        elif case == 2:
            assert cls == ("ok-new" if s.info.final_action == s.info.llm.parsed_action else "ok-but-overridden")
        else:
            assert cls == "ok-new"


def test_old_records_derive_the_class_from_the_status():
    base = {"raw": "", "parsed_action": "x", "status": "unparseable", "beta": 0.7, "beta_source": "fixed"}
    assert LLMCall.model_validate(base).failure == "empty"
    assert LLMCall.model_validate({**base, "raw": "blah"}).failure == "unparseable"
    assert LLMCall.model_validate({**base, "status": "unknown_part", "raw": "{}"}).failure == "hallucinated-part"
    assert LLMCall.model_validate({**base, "status": "truncated"}).failure == "truncated"
    ok = {**base, "status": "ok", "raw": "{}", "parsed_action": "Replace(Cord)"}
    over = HybridLog.model_validate({"llm": ok, "case": 2, "final_action": "Replace(Lightbulb)"})
    same = HybridLog.model_validate({"llm": ok, "case": 2, "final_action": "Replace(Cord)"})
    assert (over.llm.failure, same.llm.failure) == ("ok-but-overridden", "ok-new")
    # a stored class is kept as stored
    assert LLMCall.model_validate({**base, "failure": "repeat"}).failure == "repeat"


def test_failure_class_mapping():
    assert failure_class(FailureClass.TRUNCATED, "") == FailureClass.TRUNCATED  # a cut empty answer: overthinking
    assert failure_class(FailureClass.UNPARSEABLE, "whatever", "content_filter") == FailureClass.EMPTY
    assert failure_class(FailureClass.OK_NEW, "{}", "length") == FailureClass.OK_NEW  # cut, but it named a valid action


def test_summary_counts_and_wilson_interval(problem):
    records = [run_episode(problem, make_planner("llm", llm=scripted(FIXTURE["llm"])), seed=s) for s in (0, 1)]
    (row,) = summarize_failures(records)
    assert row.answers == 20 and row.episodes == 2
    assert row.counts[FailureClass.EMPTY] == 4 and row.counts[FailureClass.OK_NEW] == 4
    assert row.ci(FailureClass.EMPTY) == pytest.approx(wilson_ci(4, 20))
    assert row.steps_to_first_valid == 8 and row.longest_repeat_run == 1
    assert row.tokens_per_useful_step == 0  # the scripted backend counts no tokens
    assert "hallucinated-part" in failures_text([row])
    (by_model,) = summarize_failures(records, by="model")
    assert set(by_model.group) == {"planner", "llm"}


def test_wilson_known_values():
    assert wilson_ci(5, 10) == pytest.approx((0.2366, 0.7634), abs=1e-4)
    lo, hi = wilson_ci(0, 20)
    assert lo == 0.0 and hi == pytest.approx(0.1611, abs=1e-4)


def test_report_has_the_failure_table_figure_and_coloured_log(llm_store, tmp_path):
    result = build_report(llm_store, tmp_path / "out")
    assert (tmp_path / "out" / "fig_failures.svg").is_file() and (tmp_path / "out" / "failures.csv").is_file()
    planners = {r["planner"] for r in result.failures}
    assert planners == {"llm", "llm+hcm"}  # greedy has no LLM answers
    llm_row = next(r for r in result.failures if r["planner"] == "llm")
    assert llm_row["answers"] > 0 and 0 <= llm_row["empty_low"] <= llm_row["empty"] <= llm_row["empty_high"] <= 1
    page = result.html.read_text(encoding="utf-8")
    assert 'id="failure-table"' in page and 'id="fig_failures"' in page
    assert 'class="fc-hallucinated-part"' in page and 'class="fc-ok-new"' in page
    assert "What the LLM got wrong" in (tmp_path / "out" / "report.md").read_text(encoding="utf-8")


def test_cli_failures(llm_store):
    runner = CliRunner()
    out = runner.invoke(app, ["failures", str(llm_store)])
    assert out.exit_code == 0, out.output
    assert "hallucinated-part" in out.output and "wall_lamp" in out.output
    by_task = runner.invoke(app, ["failures", str(llm_store), "--by", "task"])
    assert by_task.exit_code == 0 and "troubleshooting" in by_task.output and "wall_lamp" not in by_task.output
    bad = runner.invoke(app, ["failures", str(llm_store), "--by", "colour"])
    assert bad.exit_code == 2 and "--by" in bad.output


def test_records_round_trip_with_the_class(problem):
    result = run_episode(problem, make_planner("llm", llm=scripted(FIXTURE["llm"])), seed=0)
    again = EpisodeRecord.from_row(json.loads(result.to_json()))
    assert [s.info.llm.failure for s in again.steps] == [s.info.llm.failure for s in result.steps]
