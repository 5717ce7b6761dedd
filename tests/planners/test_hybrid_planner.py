"""The hybrid planner llm+hcm (docs/design.md#hybrid) through the scripted backend: Fig. 8 and the three cases."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from causalplan import load_object, make_planner, run_episode, troubleshooting_problem
from causalplan.errors import ConfigError
from causalplan.llm import LLMResponse, ScriptedBackend
from causalplan.planners.decision_log import format_episode
from causalplan.planners.hybrid import HybridPlanner
from causalplan.planners.record import EpisodeRecord, LLMCall

GOLDEN = Path(__file__).resolve().parents[1] / "golden"

# The two answers of o3-mini in the paper's Fig. 8 (wall lamp, "No light is being produced").
FIG8_ANSWERS = [
    '{"reasoning": "The lightbulb is the key component for producing light, and a common issue in wall lamps is a '
    "poor connection between the lightbulb and its socket (the Lamp_body). Since no troubleshooting has been "
    'performed yet, the next step is to inspect and ensure that the bulb is properly seated in the lamp body.", '
    '"next_step": {"action": "Inspect_and_correct_if_necessary", "parts": ["Lamp_body", "Lightbulb"]}}',
    '{"reasoning": "Since replacing the Cord did not resolve the issue, the next potential failure point is in the '
    "connection between the parts that directly affect light production. The Lightbulb is the component responsible "
    "for generating light, and if it is not properly seated or connected to the Lamp_body, it may not work. "
    'Therefore, inspecting the connection between Lamp_body and Lightbulb could reveal a loose or faulty contact.", '
    '"next_step": {"action": "Inspect_and_correct_if_necessary", "parts": ["Lamp_body", "Lightbulb"]}}',
]


def answer(action: str, *parts: str) -> str:
    return json.dumps({"reasoning": "r", "next_step": {"action": action, "parts": list(parts)}})


@pytest.fixture(scope="module")
def lamp():
    return load_object("wall_lamp")


def fig8_episode(lamp):
    backend = ScriptedBackend(FIG8_ANSWERS)
    planner = make_planner("llm+hcm", llm=backend, beta=0.7, alpha=0.9, tie_break="last")
    result = run_episode(troubleshooting_problem(lamp, "Lightbulb"), planner, seed=0)
    return result, backend


def test_fig8_trace(lamp):
    result, backend = fig8_episode(lamp)
    cases = [s.info.case for s in result.steps]
    assert cases == [2, 2]
    beliefs = result.beliefs()
    trace = [b.before["Lamp_body-Lightbulb"] for b in beliefs]
    trace.append(beliefs[-1].after["Lamp_body-Lightbulb"])
    assert trace == pytest.approx([0.1, 0.4, 0.55])
    # only the change is stored: the case-2 update and the filtered attribute
    changes = [x for s in result.steps for x in (s.info.update.before, s.info.update.after)]
    assert changes == pytest.approx([0.1, 0.4, 0.4, 0.55])
    assert [s.info.filtered for s in result.steps] == ["Cord", "Lightbulb"]
    assert result.initial_belief["Cord"] == pytest.approx(0.9) and len(result.initial_belief) == len(beliefs[0].before)
    assert [s.info.final_action for s in result.steps] == ["Replace(Cord)", "Replace(Lightbulb)"]
    assert [s.observation for s in result.steps] == [False, True]
    assert result.terminal and result.n_steps == 2 and result.reward_pct == pytest.approx(90.0)
    # The second prompt's history shows Final_a (not the LLM's suggestion) and its observation.
    assert backend.requests[1].messages[1].content.endswith("History:\nSTEP 1:\nACTION: Replace(Cord)\nOBSERVATION: Failure")
    assert "Cord" not in beliefs[1].before  # filtered after step 1


def test_fig8_log_matches_golden(lamp):
    result, _ = fig8_episode(lamp)
    text = format_episode(result) + "\n"
    golden = GOLDEN / "wall_lamp_fig8_log.txt"
    assert text == golden.read_text(encoding="utf-8"), f"log format changed; if intended, rewrite {golden}"
    assert "conflict with causal model. updated belief" in text
    assert "Final action taken: Replace(Cord)" in text and text.rstrip().endswith("Success")


def test_record_round_trips_through_json_and_replays_the_same_belief(lamp):
    result, _ = fig8_episode(lamp)
    row = json.loads(result.to_json())
    again = EpisodeRecord.from_row(row)
    assert again == result
    assert again.beliefs() == result.beliefs()
    step = row["steps"][0]["info"]
    assert step["type"] == "hybrid" and step["update"]["attribute"] == "Lamp_body-Lightbulb"
    assert "belief_before" not in step and "belief_after" not in step  # the change, not two copies
    assert set(step["llm"]) == set(LLMCall.model_fields)


def test_case_3_executes_the_llm_action(lamp):
    backend = ScriptedBackend([answer("Inspect_and_correct_if_necessary", "Cord", "Lightbulb"), answer("Replace", "Cord")])
    planner = HybridPlanner(llm=backend, tie_break="first")
    result = run_episode(troubleshooting_problem(lamp, "Cord"), planner, seed=1)
    assert [s.info.case for s in result.steps] == [3, 3]
    assert [s.action for s in result.steps] == ["Inspect_and_correct_if_necessary(Lightbulb, Cord)", "Replace(Cord)"]
    assert result.steps[0].info.update is None
    before, after = result.beliefs()[0]
    assert before == after


def test_case_1_on_invalid_or_repeated_answers(lamp):
    backend = ScriptedBackend(["no idea", answer("Replace", "Socket"), answer("Replace", "Cord")])
    planner = HybridPlanner(llm=backend, tie_break="first")
    result = run_episode(troubleshooting_problem(lamp, "Lightbulb"), planner, seed=2)
    # greedy "first" over the 0.9 attributes: Lightbulb-Cord, Lightbulb, then Cord
    assert [s.info.case for s in result.steps] == [1, 1]
    assert [s.action for s in result.steps] == ["Inspect_and_correct_if_necessary(Lightbulb, Cord)", "Replace(Lightbulb)"]
    assert [s.info.llm.failure for s in result.steps] == ["unparseable", "hallucinated-part"]
    assert all(s.kind == "new" for s in result.steps)  # the hybrid never wastes a step


def test_repeat_suggestion_is_case_1(lamp):
    backend = ScriptedBackend([answer("Replace", "Cord"), answer("Replace", "Cord"), answer("Replace", "Cord")])
    result = run_episode(troubleshooting_problem(lamp, "Lightbulb"), HybridPlanner(llm=backend, tie_break="last"), seed=0)
    assert [s.info.case for s in result.steps] == [3, 1]
    assert result.steps[1].info.llm.failure == "repeat"


def test_beta_from_logprobs(lamp):
    p = 0.8
    reply = LLMResponse(text=FIG8_ANSWERS[0], token_logprobs=(math.log(p),) * 5)
    backend = ScriptedBackend([reply, reply])
    planner = HybridPlanner(llm=backend, beta="logprobs", tie_break="last")
    result = run_episode(troubleshooting_problem(lamp, "Lightbulb"), planner, seed=0)
    assert backend.requests[0].settings.logprobs is True
    assert result.steps[0].info.llm.beta == pytest.approx(p)
    assert result.beliefs()[0].after["Lamp_body-Lightbulb"] == pytest.approx((0.1 + p) / 2)


def test_beta_falls_back_when_no_logprobs(lamp):
    backend = ScriptedBackend(FIG8_ANSWERS)
    result = run_episode(
        troubleshooting_problem(lamp, "Lightbulb"),
        HybridPlanner(llm=backend, beta="logprobs", tie_break="last", logprobs_fallback=True),  # else a fault
        seed=0,
    )
    assert result.steps[0].info.llm.beta_source == "fallback"
    assert result.steps[0].info.llm.beta == 0.7


def test_rerun_with_same_seed_is_served_from_cache(lamp, tmp_path):
    problem = troubleshooting_problem(lamp, "Lightbulb")
    cache = tmp_path / "cache.sqlite"
    first = ScriptedBackend(FIG8_ANSWERS)
    r1 = run_episode(problem, HybridPlanner(llm=first, tie_break="last", cache=True, cache_path=cache), seed=7)
    assert first.remaining == 0 and not any(s.info.llm.cache_hit for s in r1.steps)
    again = ScriptedBackend()  # nothing queued: every answer must come from the cache
    r2 = run_episode(problem, HybridPlanner(llm=again, tie_break="last", cache=True, cache_path=cache), seed=7)
    assert all(s.info.llm.cache_hit for s in r2.steps) and not again.requests
    assert [s.action for s in r2.steps] == [s.action for s in r1.steps]
    other = ScriptedBackend(FIG8_ANSWERS)
    run_episode(problem, HybridPlanner(llm=other, tie_break="last", cache=True, cache_path=cache), seed=8)
    assert len(other.requests) == 2  # another seed → another sample index → not cached


def test_same_seed_same_trajectory_with_random_ties(lamp):
    def play(seed):
        backend = ScriptedBackend(["?"] * 10)
        return [s.action for s in run_episode(troubleshooting_problem(lamp, "Cord"), HybridPlanner(llm=backend), seed=seed).steps]

    # pinned: the three HCM attributes tie at α; seed 3 tries them in this order
    assert [str(a) for a in play(3)] == [
        "Inspect_and_correct_if_necessary(Lightbulb, Cord)", "Replace(Lightbulb)", "Replace(Cord)",
    ]
    assert play(3) == play(3)
    assert len({tuple(play(seed)) for seed in range(10)}) > 1  # the ties really are broken by the seed


def test_settings_and_validation():
    planner = make_planner("llm+hcm", llm=ScriptedBackend(), beta=0.6, alpha=0.8, temperature=0.2, max_tokens=99)
    s = planner.settings()
    json.dumps(s)
    assert (s["beta"], s["alpha"], s["temperature"], s["max_tokens"], s["cache"]) == (0.6, 0.8, 0.2, 99, False)
    assert planner.name == "llm+hcm"
    for bad in ({"beta": 1.5}, {"beta": "confidence"}, {"alpha": -1}, {"tie_break": "middle"}):
        with pytest.raises(ConfigError):
            make_planner("llm+hcm", llm=ScriptedBackend(), **bad)
