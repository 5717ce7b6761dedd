"""Let the project's own planners (greedy, random, oracle, llm, llm+hcm, pomcp...) act in a causalplan env.

:class:`PlannerAgent` turns a :class:`~causalplan.planners.base.Planner` into an agent that reads the
env's step results; :func:`play` plays one episode with it and returns the same
:class:`~causalplan.planners.record.EpisodeRecord` as :func:`causalplan.planners.run.run_episode`
(same seed → same trajectory and rewards), built by the same
:func:`~causalplan.planners.run.episode_record`. The planner's randomness comes from its own generator
(``numpy.random.default_rng(seed)``, as in ``run_episode``), the fault's from the env's ``np_random``.
"""

from __future__ import annotations

import time
from typing import Any

import gymnasium
import numpy as np

from causalplan.gym.env import LAST_SUCCESS, CausalplanEnv, Observation
from causalplan.planners.base import Decision, Planner, Policy
from causalplan.planners.record import EpisodeRecord, Step
from causalplan.planners.run import episode_record, policy_belief
from causalplan.pomdp.actions import Action, AnyAction
from causalplan.pomdp.problem import StepOutcome
from causalplan.pomdp.reward import StepKind


def _causalplan_env(env: gymnasium.Env) -> CausalplanEnv:
    inner = env.unwrapped
    if not isinstance(inner, CausalplanEnv):
        raise TypeError(f"PlannerAgent needs a causalplan env, got {type(inner).__name__}")
    return inner


class PlannerAgent:
    """A planner acting through the Gymnasium interface of a causalplan env.

    Call :meth:`start` after ``env.reset()``, then alternate ``action = agent.act()``,
    ``env.step(action)`` and :meth:`observe` with what the step returned.
    """

    def __init__(self, planner: Planner, env: gymnasium.Env):
        self.planner = planner
        self.env = env
        self._policy: Policy | None = None
        self._decision: Decision | None = None
        self.steps: list[Step] = []
        self.prior: dict[str, float] | None = None  # B_0 of a planner with a factored belief
        self.planner_s = 0.0

    def start(self, rng: np.random.Generator | int | None = None) -> None:
        """A fresh policy for the episode the env was just reset to (``rng``: a generator or a seed)."""
        rng = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
        t0 = time.perf_counter()
        self._policy = self.planner.start(_causalplan_env(self.env).problem, rng)
        self.planner_s = time.perf_counter() - t0
        self.prior = policy_belief(self._policy)
        self._decision = None
        self.steps = []

    def act(self) -> int | AnyAction:
        """The planner's next action: an index of the action space, or (for an answer that names no action
        of the task, e.g. an LLM's unparseable one) the invalid action object, which the env scores as a
        wasted step."""
        if self._policy is None:
            raise RuntimeError("call start() after env.reset() first")
        t0 = time.perf_counter()
        self._decision = self._policy.decide(self.steps)
        self.planner_s += time.perf_counter() - t0
        action = self._decision.action
        problem = _causalplan_env(self.env).problem
        index = problem.attribute_index.get(action.attribute) if action.attribute is not None else None
        if isinstance(action, Action) and index is not None and problem.actions[index] == action:
            return index
        return action

    def observe(self, observation: Observation, reward: Any, terminated: bool, truncated: bool, info: dict[str, Any]) -> Step:
        """Tell the policy the outcome of the action :meth:`act` returned; returns the recorded step."""
        if self._policy is None or self._decision is None:
            raise RuntimeError("observe() follows act()")
        decision, self._decision = self._decision, None
        outcome = StepOutcome(
            observation=observation["last"] == LAST_SUCCESS,
            kind=StepKind(info["kind"]),
            terminal=terminated,
            truncated=truncated,
            reward=info["paper_reward"],
            basu_reward=info["basu_reward"],
        )
        t0 = time.perf_counter()
        self._policy.observe(decision, outcome)
        self.planner_s += time.perf_counter() - t0
        step = Step(
            step=info["steps"],
            action=info["action"],
            attribute=info["attribute"],
            kind=outcome.kind,
            observation=outcome.observation,
            reward=outcome.reward,
            basu_reward=outcome.basu_reward,
            info=decision.info,
        )
        self.steps.append(step)
        return step


def play(
    env: gymnasium.Env, planner: Planner, seed: int | None = None, *, options: dict[str, Any] | None = None
) -> EpisodeRecord:
    """Play one episode of ``planner`` in ``env`` (reset with ``seed`` and ``options``) to its end."""
    started = time.perf_counter()
    observation, info = env.reset(seed=seed, options=options)
    agent = PlannerAgent(planner, env)
    agent.start(np.random.default_rng(seed))
    terminated = truncated = False
    while not (terminated or truncated):
        observation, reward, terminated, truncated, info = env.step(agent.act())
        agent.observe(observation, reward, terminated, truncated, info)
    return episode_record(
        _causalplan_env(env).problem,
        planner,
        seed,
        agent.steps,
        terminal=terminated,
        prior=agent.prior,
        elapsed_s=time.perf_counter() - started,
        planner_s=agent.planner_s,
    )
