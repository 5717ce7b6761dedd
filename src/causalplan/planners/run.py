"""The episode loop: a planner's policy against the environment, recorded step by step."""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from causalplan.planners.base import Planner, Policy
from causalplan.planners.record import CausalModelRef, EpisodeRecord, Step
from causalplan.pomdp.belief import FactoredBelief
from causalplan.pomdp.problem import Environment, Problem

StepCallback = Callable[[Step], None]


def policy_belief(policy: Policy) -> dict[str, float] | None:
    """The belief a policy with a factored belief holds (its ``belief`` attribute) as labels → probabilities,
    else None; read when the policy starts, it is the record's B_0 (B_0 itself is made by
    :func:`causalplan.planners.greedy.initial_belief`)."""
    belief = getattr(policy, "belief", None)
    return belief.as_dict() if isinstance(belief, FactoredBelief) else None


def json_value(value: Any) -> Any:
    """Numpy scalars, sets and other odd values (in planner settings) as plain JSON values."""
    if hasattr(value, "item"):
        return value.item()
    if isinstance(value, (set, frozenset, tuple)):
        return list(value)
    return str(value)


def episode_record(
    problem: Problem,
    planner: Planner,
    seed: int | None,
    steps: Sequence[Step],
    *,
    terminal: bool,
    prior: dict[str, float] | None = None,
    elapsed_s: float = 0.0,
    planner_s: float = 0.0,
) -> EpisodeRecord:
    """The record of an episode played with ``planner`` on ``problem`` (what was played, the steps, the totals)."""
    hcm = problem.causal_model
    return EpisodeRecord(
        object=problem.object.name,
        task=str(problem.task),
        fault=problem.fault.label if problem.fault else None,
        causal_model=CausalModelRef(name=hcm.name, source=str(hcm.source), digest=hcm.digest()),
        planner=planner.name,
        planner_settings=json.loads(json.dumps(planner.settings(), default=json_value)),
        seed=seed,
        steps=list(steps),
        initial_belief=prior,
        terminal=terminal,
        max_reward=problem.max_reward,
        basu_max_reward=problem.basu_max_reward,
        elapsed_s=elapsed_s,
        planner_s=planner_s,
    )  # type: ignore[call-arg]  # the totals are filled in from the steps


def run_episode(
    problem: Problem,
    planner: Planner,
    seed: int | None = None,
    *,
    rng: np.random.Generator | None = None,
    on_step: StepCallback | None = None,
    on_start: Callable[[dict[str, float] | None], None] | None = None,
) -> EpisodeRecord:
    """Play one episode to termination or the step limit.

    All randomness comes from ``rng`` (or ``numpy.random.default_rng(seed)``), so the same
    seed gives the same trajectory. ``on_start`` gets B_0 (None without a factored belief)
    before the first step, ``on_step`` every executed step (e.g. to print a live trace).
    """
    rng = rng if rng is not None else np.random.default_rng(seed)
    env = Environment(problem)
    started = time.perf_counter()
    planning = 0.0
    t0 = time.perf_counter()
    policy = planner.start(problem, rng)
    planning += time.perf_counter() - t0
    prior = policy_belief(policy)
    if on_start is not None:
        on_start(prior)
    steps: list[Step] = []
    while not env.done:
        t0 = time.perf_counter()
        decision = policy.decide(steps)
        planning += time.perf_counter() - t0
        outcome = env.step(decision.action)
        t0 = time.perf_counter()
        policy.observe(decision, outcome)
        planning += time.perf_counter() - t0
        attr = decision.action.attribute
        step = Step(
            step=env.steps,
            action=str(decision.action),
            attribute=attr.label if attr is not None else None,
            kind=outcome.kind,
            observation=outcome.observation,
            reward=outcome.reward,
            basu_reward=outcome.basu_reward,
            info=decision.info,
        )
        steps.append(step)
        if on_step is not None:
            on_step(step)
    return episode_record(
        problem, planner, seed, steps, terminal=env.terminal, prior=prior,
        elapsed_s=time.perf_counter() - started, planner_s=planning,
    )
