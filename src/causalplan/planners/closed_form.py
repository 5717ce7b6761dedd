"""Exact expected rewards of the greedy and random planners (no simulation).

Greedy on the factored belief never re-ranks: filtering only removes attributes, so it
plays the attributes in order of prior probability, uniformly at random within a tie
group. With the HCM prior there are two groups: the h attributes in the causal model
(probability α > 0.5) first, then the m others. Random play is one group of all A.

The episode ends on the step that acts on the last true attribute. If t of the k true
attributes lie in the first group and k - t in the second, the expected position of the
last one is

    E[s] = t (h + 1) / (t + 1)                  if k - t = 0
    E[s] = h + (k - t)(m + 1) / (k - t + 1)     otherwise

(the expected maximum of j positions drawn without replacement from 1..N is
j (N + 1) / (j + 1)). Then the paper reward is (P + n) - (E[s] - 1) and the Basu et al.
reward is A - E[s] (greedy never repeats). For troubleshooting, average over the faults.

The whole distribution of the episode's length is as exact (:func:`steps_distribution`): the last of j
true attributes among N shuffled positions is at s with probability C(s - 1, j - 1) / C(N, j). With the
``first`` or ``last`` tie-break the order within a group is fixed, and so is the length.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from causalplan.objects.attribute import Task
from causalplan.objects.causal_model import CausalModel
from causalplan.objects.object_model import EXPERT, ObjectModel
from causalplan.pomdp.belief import DEFAULT_ALPHA
from causalplan.pomdp.problem import Problem
from causalplan.pomdp.problems import make_problems


def expected_max_position(j: int, n: int) -> float:
    """E[max] of j distinct positions drawn uniformly from 1..n (0 if j = 0)."""
    return j * (n + 1) / (j + 1) if j else 0.0


def expected_steps(problem: Problem, prior: str = "hcm", alpha: float = DEFAULT_ALPHA) -> float:
    """E[steps] of greedy with the given prior (``none`` = random order, which is also the random planner)."""
    k = len(problem.truth)
    if prior == "none" or alpha == 0.5:
        return expected_max_position(k, problem.n_actions)
    first = problem.hcm_attributes()
    if alpha < 0.5:  # the causal model's attributes come last
        first = frozenset(problem.attributes) - first
    h = len(first)
    m = problem.n_actions - h
    t = len(problem.truth & first)
    if t == k:
        return expected_max_position(t, h)
    return h + expected_max_position(k - t, m)


def steps_distribution(
    problem: Problem, prior: str = "hcm", alpha: float = DEFAULT_ALPHA, tie_break: str = "random"
) -> tuple[float, ...]:
    """P(steps = s) for s = 1 … A of greedy with the given prior (``none``: random play, the random planner)
    and tie-break (``random``: uniform within a tie group; ``first`` / ``last``: attribute order, forwards or
    backwards), as the module docstring says. Its mean is :func:`expected_steps` (for a random tie-break)."""
    n, truth = problem.n_actions, problem.truth
    out = [0.0] * n
    if prior == "none" or alpha == 0.5:
        groups = [list(problem.attributes)]
    else:
        first = problem.hcm_attributes()
        if alpha < 0.5:
            first = frozenset(problem.attributes) - first
        groups = [[a for a in problem.attributes if a in first], [a for a in problem.attributes if a not in first]]
    groups = [g for g in groups if g]
    if tie_break != "random":  # a fixed order: the length is the position of the last true attribute
        order = [a for g in groups for a in (g if tie_break == "first" else reversed(g))]
        out[max(i for i, a in enumerate(order) if a in truth)] = 1.0
        return tuple(out)
    offset = 0
    for i, group in enumerate(groups):
        j = sum(a in truth for a in group)
        later = sum(a in truth for g in groups[i + 1:] for a in g)
        if later:  # the whole group is played before the last true attribute
            offset += len(group)
            continue
        for s in range(max(j, 1), len(group) + 1):
            out[offset + s - 1] = math.comb(s - 1, j - 1) / math.comb(len(group), j) if j else 0.0
        break
    return tuple(out)


@dataclass(frozen=True)
class ExpectedReward:
    steps: float
    reward: float  # paper units
    max_reward: float
    basu_reward: float
    basu_max_reward: float

    @property
    def reward_pct(self) -> float:
        return 100 * self.reward / self.max_reward

    @property
    def basu_reward_pct(self) -> float:
        return 100 * self.basu_reward / self.basu_max_reward


def expected_reward(problem: Problem, prior: str = "hcm", alpha: float = DEFAULT_ALPHA) -> ExpectedReward:
    s = expected_steps(problem, prior, alpha)
    return ExpectedReward(
        steps=s,
        reward=problem.terminal_bonus - (s - 1),
        max_reward=problem.max_reward,
        basu_reward=problem.n_actions - s,
        basu_max_reward=problem.basu_max_reward,
    )


def expected_task_reward(
    obj: ObjectModel,
    task: Task | str,
    prior: str = "hcm",
    alpha: float = DEFAULT_ALPHA,
    causal_model: CausalModel | str = EXPERT,
    faults: list[str] | None = None,
) -> ExpectedReward:
    """Expected reward on a task, averaged over every fault location for troubleshooting (or over ``faults``)."""
    rows = [expected_reward(p, prior, alpha) for p in make_problems(obj, task, faults=faults, causal_model=causal_model)]
    n = len(rows)
    return ExpectedReward(
        steps=sum(r.steps for r in rows) / n,
        reward=sum(r.reward for r in rows) / n,
        max_reward=sum(r.max_reward for r in rows) / n,
        basu_reward=sum(r.basu_reward for r in rows) / n,
        basu_max_reward=sum(r.basu_max_reward for r in rows) / n,
    )


@dataclass(frozen=True)
class References:
    """The two closed-form references of an object and task (``causalplan references``, the report's
    reference lines): greedy with the HCM prior (the expert causal model, α) — the ceiling a planner
    that only reorders by the prior reaches — and random play."""

    greedy: ExpectedReward
    random: ExpectedReward


def references(
    obj: ObjectModel, task: Task | str, alpha: float = DEFAULT_ALPHA, faults: list[str] | None = None
) -> References:
    """Greedy (HCM prior, expert model, ``alpha``) and random expected rewards on ``task`` (every fault
    location averaged, or the ``faults`` named: those a grid played)."""
    return References(expected_task_reward(obj, task, "hcm", alpha, faults=faults),
                      expected_task_reward(obj, task, "none", faults=faults))
