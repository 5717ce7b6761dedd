"""The typed episode record: totals, the JSON / store-row form, belief replay, and third-party logs."""

from __future__ import annotations

import json
from collections.abc import Sequence

import numpy as np
import pytest
from pydantic import ValidationError

from causalplan import load_object, make_planner, run_episode, troubleshooting_problem
from causalplan.planners.base import Decision
from causalplan.planners.record import (
    ROW_ALIASES,
    BeliefUpdate,
    EpisodeRecord,
    ExtraLog,
    GreedyLog,
    HybridLog,
    LLMCall,
    NoLog,
    Step,
    replay_beliefs,
)
from causalplan.pomdp.problem import Problem, StepOutcome
from causalplan.pomdp.reward import StepKind


def _call() -> LLMCall:
    return LLMCall(raw="x", parsed_action="Replace(A)", status="ok", beta=0.7, beta_source="fixed", prompt_tokens=5,
                   completion_tokens=2, latency_s=0.25)


def _step(n: int, attribute: str, info: object, reward: int = -1) -> Step:
    return Step(step=n, action=f"Replace({attribute})", attribute=attribute, kind=StepKind.NEW, observation=False,
                reward=reward, basu_reward=reward, info=info)  # type: ignore[arg-type]


def test_replay_applies_the_update_then_the_filter() -> None:
    prior = {"A": 0.1, "B": 0.9, "C": 0.1}
    steps = [
        _step(1, "B", HybridLog(llm=_call(), case=2, update=BeliefUpdate(attribute="A", before=0.1, after=0.4),
                                filtered="B", final_action="Replace(B)")),
        _step(2, "A", GreedyLog(belief=0.4, filtered="A")),
        _step(3, "C", HybridLog(llm=_call(), case=3, filtered="C", final_action="Replace(C)"), reward=2),
    ]
    beliefs = replay_beliefs(prior, steps)
    assert beliefs is not None
    assert [b.before for b in beliefs] == [{"A": 0.1, "B": 0.9, "C": 0.1}, {"A": 0.4, "C": 0.1}, {"C": 0.1}]
    assert [b.after for b in beliefs] == [{"A": 0.4, "B": 0.9, "C": 0.1}, {"A": 0.4, "C": 0.1}, {"C": 0.1}]
    assert replay_beliefs(None, steps) is None
    record = EpisodeRecord(object="o", task="troubleshooting", planner="p", steps=steps, initial_belief=prior,
                           terminal=True, max_reward=5, basu_max_reward=4)  # type: ignore[call-arg]
    assert (record.n_steps, record.reward, record.prompt_tokens, record.completion_tokens) == (3, 0, 10, 4)
    assert record.llm_s == pytest.approx(0.5) and record.reward_pct == 0.0


def test_totals_that_disagree_with_the_steps_are_refused() -> None:
    steps = [_step(1, "A", NoLog(), reward=3)]
    with pytest.raises(ValidationError, match="reward = 4 disagrees"):
        EpisodeRecord(object="o", task="assembly", planner="p", steps=steps, terminal=True, max_reward=3,
                      basu_max_reward=3, n_steps=1, reward=4, basu_reward=3)


def test_the_json_uses_the_python_names_and_the_store_row_its_documented_aliases() -> None:
    lamp = load_object("wall_lamp")
    result = run_episode(troubleshooting_problem(lamp, "Cord"), make_planner("greedy", prior="none"), seed=3)
    data = json.loads(result.to_json())  # what `causalplan run --json` prints
    assert set(data) == set(EpisodeRecord.model_fields) | {"reward_pct", "basu_reward_pct"}  # every field by its name
    assert data["n_steps"] == result.n_steps == len(data["steps"]) > 1
    assert [s["action"] for s in data["steps"]] == result.actions
    # the store's two columns of another name (since its first schema): documented, and only in the row
    assert ROW_ALIASES == {"n_steps": "steps", "steps": "trajectory"}
    row = json.loads(json.dumps(result.to_row()))
    assert row["steps"] == result.n_steps == len(row["trajectory"]) and "n_steps" not in row
    assert {k: v for k, v in row.items() if k not in ("steps", "trajectory")} == {
        k: v for k, v in data.items() if k not in ("steps", "n_steps")}
    assert EpisodeRecord.from_row(data) == EpisodeRecord.from_row(row) == result


def test_a_row_without_its_trajectory_keeps_the_stored_totals() -> None:
    lamp = load_object("wall_lamp")
    result = run_episode(troubleshooting_problem(lamp, "Cord"), make_planner("greedy", prior="none"), seed=3)
    row = json.loads(json.dumps(result.to_row()))
    assert row["steps"] == result.n_steps == len(row["trajectory"]) and row["reward_pct"] == result.reward_pct
    assert EpisodeRecord.from_row(row) == result
    summary = EpisodeRecord.from_row({k: v for k, v in row.items() if k not in ("trajectory", "initial_belief")})
    assert summary.steps == [] and (summary.n_steps, summary.reward) == (result.n_steps, result.reward)
    assert summary.beliefs() is None and result.beliefs() is not None


def test_a_third_party_dict_log_is_kept_as_an_extra_log() -> None:
    class Mine:
        name = "mine"

        def start(self, problem: Problem, rng: np.random.Generator) -> Mine:
            self.problem = problem
            return self

        def decide(self, history: Sequence[Step]) -> Decision:
            return Decision(self.problem.action_for(self.problem.attributes[len(history)]), {"score": 1.5})

        def observe(self, decision: Decision, outcome: StepOutcome) -> None:
            pass

        def settings(self) -> dict[str, object]:
            return {"x": np.float64(2.0)}

    lamp = load_object("wall_lamp")
    result = run_episode(troubleshooting_problem(lamp, "Cord"), Mine(), seed=0)
    assert all(isinstance(s.info, ExtraLog) and s.info.values == {"score": 1.5} for s in result.steps)
    assert result.planner_settings == {"x": 2.0} and result.initial_belief is None
    assert EpisodeRecord.from_row(json.loads(result.to_json())) == result
