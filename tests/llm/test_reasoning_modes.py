"""The ``reasoning`` option (full | short | none), and where LLM planners run, without a model."""

from __future__ import annotations

import json

import pytest

from causalplan import load_object, troubleshooting_problem
from causalplan.errors import ConfigError
from causalplan.llm.backends.registry import concurrency_of
from causalplan.llm.backends.scripted import ScriptedBackend
from causalplan.llm.parsing import REASONING_MAX_CHARS, SHORT_REASONING_MAX_CHARS, FailureClass, answer_schema, parse_answer
from causalplan.llm.prompts import ANSWER_FORMAT, build_messages, system_prompt
from causalplan.planners.llm import LLMPlanner
from causalplan.planners.registry import planner_info


@pytest.fixture(scope="module")
def problem():
    return troubleshooting_problem(load_object("wall_lamp"), "Lightbulb")


def test_schema_per_reasoning_mode(problem) -> None:
    full = answer_schema(problem)
    assert full["required"] == ["reasoning", "next_step"]
    assert full["properties"]["reasoning"]["maxLength"] == REASONING_MAX_CHARS
    short = answer_schema(problem, REASONING_MAX_CHARS, "short")
    assert short["properties"]["reasoning"]["maxLength"] == SHORT_REASONING_MAX_CHARS
    assert answer_schema(problem, 10, "short")["properties"]["reasoning"]["maxLength"] == 10  # the tighter bound wins
    none = answer_schema(problem, REASONING_MAX_CHARS, "none")
    assert set(none["properties"]) == {"next_step"} and none["required"] == ["next_step"]
    assert none["properties"]["next_step"] == full["properties"]["next_step"]
    with pytest.raises(ValueError, match="reasoning must be one of"):
        answer_schema(problem, REASONING_MAX_CHARS, "long")


def test_prompt_per_reasoning_mode(problem) -> None:
    obj, task = problem.object, problem.task
    assert system_prompt(obj, task) == system_prompt(obj, task, "full")
    assert ANSWER_FORMAT in system_prompt(obj, task) and "2. Explain your reasoning.\n" in system_prompt(obj, task)
    short = system_prompt(obj, task, "short")
    assert "at most 40 characters" in short and ANSWER_FORMAT not in short
    none = system_prompt(obj, task, "none")
    assert '"reasoning"' not in none and "give the action only" in none
    # only the output rules change: the task description, the parts and the history are the same
    assert build_messages(obj, task, [], "none")[1] == build_messages(obj, task, [])[1]
    assert none.split("[Output rules")[0] == system_prompt(obj, task).split("[Output rules")[0]


def test_an_answer_without_reasoning_parses(problem) -> None:
    text = json.dumps({"next_step": {"action": "Replace", "parts": ["Lightbulb"]}})
    parsed = parse_answer(text, problem)
    assert parsed.failure == FailureClass.OK_NEW and parsed.reasoning is None and str(parsed.action) == "Replace(Lightbulb)"


def test_planner_sends_the_mode_it_was_given(problem) -> None:
    answer = json.dumps({"next_step": {"action": "Replace", "parts": ["Lightbulb"]}})
    backend = ScriptedBackend([answer])
    planner = LLMPlanner(llm=backend, reasoning="none", constrained=True)
    import numpy as np

    policy = planner.start(problem, np.random.default_rng(0))
    assert "reasoning" not in policy.schema["properties"]
    decision = policy.decide([])
    assert str(decision.action) == "Replace(Lightbulb)"
    assert planner.settings()["reasoning"] == "none"
    with pytest.raises(ConfigError, match="reasoning"):
        LLMPlanner(llm=ScriptedBackend([answer]), reasoning="brief")


def test_embedded_planners_run_in_processes_and_http_ones_in_threads() -> None:
    assert concurrency_of("smollm2") == "process"
    assert concurrency_of("openai:gpt-4o") == "thread"
    assert planner_info("llm").runs_in({"llm": "smollm2"}) == "process"
