"""The LLM planner ``llm`` (paper §3.2): the LLM's action executed as is; invalid answers waste steps."""

from __future__ import annotations

import json

import pytest

from causalplan import assembly_problem, load_object, make_planner, run_episode, troubleshooting_problem
from causalplan.llm import ScriptedBackend
from causalplan.planners.decision_log import format_step
from causalplan.planners.llm import LLMPlanner


def answer(action: str, *parts: str) -> str:
    return json.dumps({"reasoning": "r", "next_step": {"action": action, "parts": list(parts)}})


@pytest.fixture(scope="module")
def lamp():
    return load_object("wall_lamp")


def test_actions_are_executed_as_is(lamp):
    backend = ScriptedBackend(
        [
            "I cannot decide.",  # unparseable
            answer("Replace", "Socket"),  # unknown part
            answer("Replace", "Cord"),
            answer("Replace", "cord"),  # repeat
            answer("Replace", "Lightbulb"),
        ]
    )
    result = run_episode(troubleshooting_problem(lamp, "Lightbulb"), make_planner("llm", llm=backend), seed=0)
    assert [s.kind for s in result.steps] == ["invalid", "invalid", "new", "repeat", "new"]
    assert [s.info.llm.failure for s in result.steps] == ["unparseable", "hallucinated-part", "ok-new", "repeat", "ok-new"]
    assert result.terminal and result.n_steps == 5
    assert result.reward == (6 + 4) - 4
    assert result.basu_reward == -1 - 1 - 1 - 10 + (-1 + 10)
    last_prompt = backend.requests[-1].messages[1].content
    assert last_prompt.endswith(
        "STEP 1:\nACTION: (no valid action: unparseable)\nOBSERVATION: Failure\n"
        "STEP 2:\nACTION: Replace(Socket)\nOBSERVATION: Failure\n"
        "STEP 3:\nACTION: Replace(Cord)\nOBSERVATION: Failure\n"
        "STEP 4:\nACTION: Replace(Cord)\nOBSERVATION: Failure"
    )


def test_an_empty_answer_is_classed_empty_and_the_prompt_keeps_its_words(lamp):
    """A refusal is ``empty`` from the parse on; the history still shows it as before the one class
    existed, so prompts (and the response cache's keys) did not change."""
    backend = ScriptedBackend(["I'm sorry, but I can't help with that.", answer("Replace", "Lightbulb")])
    result = run_episode(troubleshooting_problem(lamp, "Lightbulb"), make_planner("llm", llm=backend), seed=0)
    assert result.steps[0].info.llm.failure == "empty" and result.steps[0].action.startswith("Invalid[empty]")
    history = backend.requests[-1].messages[1].content
    assert history.endswith("STEP 1:\nACTION: (no valid action: unparseable)\nOBSERVATION: Failure")


def test_runs_to_the_step_limit(lamp):
    backend = ScriptedBackend([answer("Connect", "Cord", "Backplate")] * 6)
    result = run_episode(assembly_problem(lamp), LLMPlanner(llm=backend), seed=0)
    assert result.n_steps == 6 and not result.terminal
    assert [s.kind for s in result.steps] == ["new"] + ["repeat"] * 5


def test_log_and_settings(lamp):
    backend = ScriptedBackend([answer("Replace", "Lightbulb")])
    planner = LLMPlanner(llm=backend, constrained=True)
    result = run_episode(troubleshooting_problem(lamp, "Lightbulb"), planner, seed=0)
    step = result.steps[0]
    assert step.info.type == "llm" and step.info.final_action == "Replace(Lightbulb)"
    assert step.info.llm.parsed_action == "Replace(Lightbulb)"
    text = format_step(step)
    assert "Final action taken: Replace(Lightbulb)" in text and text.endswith("Success")
    settings = planner.settings()
    assert "alpha" not in settings and settings["constrained"] is True
    # constrained decoding sends the answer schema with the request
    assert backend.requests[0].settings.response_schema is not None
    json.dumps(settings)


def test_sample_index_comes_from_the_seed(lamp):
    def index(seed):
        backend = ScriptedBackend([answer("Replace", "Lightbulb")])
        run_episode(troubleshooting_problem(lamp, "Lightbulb"), LLMPlanner(llm=backend), seed=seed)
        return backend.requests[0].sample_index

    assert index(1) == index(1) != index(2)
