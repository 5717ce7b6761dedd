"""Option ``samples`` (k answers per step) and the selection rules first / vote / hcm / logprob."""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import pytest

from causalplan import load_object, make_planner, run_episode, troubleshooting_problem
from causalplan.errors import ConfigError
from causalplan.llm import CachedBackend, LLMResponse, ResponseCache, ScriptedBackend
from causalplan.llm.backends.base import GenerationSettings, LLMRequest, Message
from causalplan.planners.record import EpisodeRecord, llm_calls

INSPECT = "Inspect_and_correct_if_necessary"


def answer(action: str, *parts: str, lp: float | None = None, tokens: int = 0) -> LLMResponse:
    text = json.dumps({"reasoning": "r", "next_step": {"action": action, "parts": list(parts)}})
    logprobs = None if lp is None else (math.log(lp),) * 3
    return LLMResponse(text=text, token_logprobs=logprobs, completion_tokens=tokens, prompt_tokens=tokens)


@pytest.fixture(scope="module")
def lamp():
    return troubleshooting_problem(load_object("wall_lamp"), "Lightbulb")


def first_step(problem, planner_name, answers, **options):
    backend = ScriptedBackend(answers)
    planner = make_planner(planner_name, llm=backend, **options)
    record = run_episode(problem, planner, seed=0)
    return record, backend


def test_vote_picks_the_action_most_answers_name(lamp):
    answers = [answer("Replace", "Cord", lp=0.9), answer("Replace", "Lightbulb", lp=0.5), answer("Replace", "Lightbulb", lp=0.4)]
    record, backend = first_step(lamp, "llm", answers, samples=3, selection="vote")
    step = record.steps[0]
    assert step.action == "Replace(Lightbulb)" and record.terminal
    assert len(step.info.samples) == 3 and step.info.selection == "vote"
    # distinct sample indices, one per sample; the same prompt
    indices = [r.sample_index for r in backend.requests]
    assert len(set(indices)) == 3 and indices[1] == indices[0] + 1
    assert len({r.messages for r in backend.requests}) == 1
    assert all(r.settings.logprobs for r in backend.requests)  # vote breaks ties by token probability


def test_vote_ties_go_to_the_higher_token_probability(lamp):
    answers = [answer("Replace", "Cord", lp=0.5), answer("Replace", "Lightbulb", lp=0.8)]
    record, _ = first_step(lamp, "llm", answers + [answer("Replace", "Lightbulb")] * 2, samples=2, selection="vote")
    assert record.steps[0].action == "Replace(Lightbulb)"


def test_logprob_picks_the_most_probable_answer(lamp):
    answers = [answer("Replace", "Lightbulb", lp=0.3), answer("Replace", "Cord", lp=0.95)]
    record, _ = first_step(lamp, "llm", answers + [answer("Replace", "Lightbulb")] * 2, samples=2, selection="logprob")
    assert record.steps[0].action == "Replace(Cord)"


def test_first_is_the_first_sample_and_tokens_count_every_sample(lamp):
    answers = [answer("Replace", "Lightbulb", tokens=10), answer("Replace", "Cord", tokens=7)]
    record, _ = first_step(lamp, "llm", answers, samples=2, selection="first")
    assert record.steps[0].action == "Replace(Lightbulb)"
    assert len(llm_calls(record.steps[0].info)) == 2
    assert record.prompt_tokens == 17 and record.completion_tokens == 17
    again = EpisodeRecord.from_row(json.loads(record.to_json()))  # the samples are stored
    assert [c.raw for c in again.steps[0].info.samples] == [c.raw for c in record.steps[0].info.samples]


def test_hcm_selection_on_llm_prefers_the_causal_model_and_falls_back_to_greedy(lamp):
    # Lamp_body-Lightbulb is not in the wall lamp's HCM (0.1 → 0.4 after one answer); Cord is (0.9)
    answers = [answer(INSPECT, "Lamp_body", "Lightbulb"), answer("Replace", "Cord")]
    finish = [answer("Replace", "Lightbulb")] * 2
    record, _ = first_step(lamp, "llm", [*answers, "nonsense", "more nonsense", *finish], samples=2, selection="hcm",
                           alpha=0.9, tie_break="first")
    assert record.steps[0].action == "Replace(Cord)"
    # step 2: no valid answer → greedy on B: the first 0.9 attribute left, Lightbulb-Cord
    assert record.steps[1].action == f"{INSPECT}(Lightbulb, Cord)" and record.steps[1].kind == "new"
    assert [c.failure for c in record.steps[1].info.samples] == ["unparseable", "unparseable"]


def test_hcm_selection_on_the_hybrid_updates_B_by_every_answer(lamp):
    twice = [answer(INSPECT, "Lamp_body", "Lightbulb")] * 2
    answers = [*twice, answer("Replace", "Backplate")]
    backend = ScriptedBackend(answers + [answer("Replace", "Lightbulb")] * 3)
    planner = make_planner("llm+hcm", llm=backend, samples=3, selection="hcm", alpha=0.9, beta=0.7, tie_break="first")
    record = run_episode(lamp, planner, seed=0)
    step = record.steps[0]
    # B(Lamp_body-Lightbulb): 0.1 → 0.4 → 0.55 (two answers), B(Backplate): 0.1 → 0.4; the highest, 0.55, is
    # chosen; it is not in the HCM: case 2 → greedy on B → Lightbulb-Cord (0.9), the answer overridden
    assert step.info.case == 2 and step.info.update.attribute == "Lamp_body-Lightbulb"
    assert step.info.update.after == pytest.approx(0.55)
    assert [u.attribute for u in step.info.more_updates] == ["Lamp_body-Lightbulb", "Backplate"]
    assert step.info.llm.failure == "ok-but-overridden"
    before, after = record.beliefs()[0]
    assert after["Lamp_body-Lightbulb"] == pytest.approx(0.55) and after["Backplate"] == pytest.approx(0.4)
    assert before["Backplate"] == pytest.approx(0.1)


def test_options_are_checked():
    with pytest.raises(ConfigError, match="samples"):
        make_planner("llm", llm=ScriptedBackend([]), samples=0)
    with pytest.raises(ConfigError, match="selection"):
        make_planner("llm", llm=ScriptedBackend([]), selection="majority")
    with pytest.raises(ConfigError, match="policy score"):
        make_planner("llm+hcm", llm=ScriptedBackend([]), selection="product")


def test_the_cache_asks_only_for_the_samples_it_lacks(tmp_path):
    inner = ScriptedBackend([f"answer {i}" for i in range(5)])
    cached = CachedBackend(inner, ResponseCache(tmp_path / "c.sqlite"))
    msgs = (Message(role="user", content="q"),)
    reqs = [LLMRequest(messages=msgs, settings=GenerationSettings(seed=i), sample_index=i) for i in range(3)]
    first = cached.generate_many(reqs[:2])
    assert [r.text for r in first] == ["answer 0", "answer 1"]
    again = cached.generate_many(reqs)
    assert [r.text for r in again] == ["answer 0", "answer 1", "answer 2"]
    assert [r.cache_hit for r in again] == [True, True, False] and len(inner.requests) == 3


sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "llm"))


def test_openai_compatible_servers_get_one_request_with_n(lamp, monkeypatch):
    pytest.importorskip("openai")
    from fake_server import fake_server

    monkeypatch.setenv("OPENAI_API_KEY", "sk-TESTSECRET0123456789abcdef")
    with fake_server("ok") as srv:
        planner = make_planner("llm", llm="openai:fake", base_url=srv.url, cache=False, retries=2, samples=4, selection="vote")
        record = run_episode(lamp, planner, seed=1)
        assert len(srv.requests) == 1 and srv.requests[0]["body"]["n"] == 4
        samples = record.steps[0].info.samples
        assert len(samples) == 4 and len({c.sample_index for c in samples}) == 4
        assert [c.prompt_tokens for c in samples] == [42, 0, 0, 0]  # the prompt counted once


def test_the_logs_show_every_sample(lamp):
    from causalplan.planners.decision_log import format_step, log_mapping

    answers = [answer("Replace", "Cord"), answer("Replace", "Socket")]
    record, _ = first_step(lamp, "llm", [*answers, answer("Replace", "Lightbulb"), "x"], samples=2, selection="first")
    mapping = log_mapping(record.steps[0])
    assert mapping["selection"] == "first"
    assert mapping["samples"] == ["Replace(Cord) [ok-new]", "Invalid[hallucinated-part]('Socket') [hallucinated-part]"]
    assert "2 answers, selection first: Replace(Cord) [ok-new]; " in format_step(record.steps[0])
