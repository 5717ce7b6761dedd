"""The episode loop: a planner's policy against the environment, recorded step by step."""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

from causalplan.planners.base import Planner
from causalplan.pomdp.problem import Environment, Problem
from causalplan.pomdp.trajectory import EpisodeResult, Step

StepCallback = Callable[[Step], None]


def run_episode(
    problem: Problem,
    planner: Planner,
    seed: int | None = None,
    *,
    rng: np.random.Generator | None = None,
    on_step: StepCallback | None = None,
) -> EpisodeResult:
    """Play one episode to termination or the step limit.

    All randomness comes from ``rng`` (or ``numpy.random.default_rng(seed)``), so the same
    seed gives the same trajectory.
    """
    rng = rng if rng is not None else np.random.default_rng(seed)
    env = Environment(problem)
    started = time.perf_counter()
    planning = 0.0
    t0 = time.perf_counter()
    policy = planner.start(problem, rng)
    planning += time.perf_counter() - t0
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
    return EpisodeResult(
        object=problem.object.name,
        task=str(problem.task),
        planner=planner.name,
        fault=problem.fault.label if problem.fault else None,
        seed=seed,
        steps=steps,
        terminal=env.terminal,
        max_reward=problem.max_reward,
        basu_max_reward=problem.basu_max_reward,
        elapsed_s=time.perf_counter() - started,
        planner_s=planning,
    )
