"""The two reward functions, computed from the same trajectory (docs/design.md#rewards).

**Paper reward** (§3.1.1.6, §3.1.2.6): -1 for each step that does not reach the terminal
state; the step that reaches it gives +(P + n) instead. An episode finished in s steps
scores (P + n) - (s - 1); one that runs out of steps scores -s. Reported as a percentage
of the maximum: assembly (P + n) - (k - 1) with k true connections, troubleshooting P + n.

**Basu et al. (2025) reward**: every step -1, a repeated action -10 instead, and the
terminal step adds +A (A = number of actions: P for assembly, P + n for troubleshooting).
Max = P - k (assembly), P + n - 1 (troubleshooting).
"""

from __future__ import annotations

from enum import StrEnum


class StepKind(StrEnum):
    """What the environment made of an executed action (stored as its value)."""

    NEW = "new"  # an action of this task on an attribute not acted on before
    REPEAT = "repeat"  # an attribute acted on before: a wasted step
    INVALID = "invalid"  # not an action of this object and task: a wasted step
    SKIP = "skip"  # causalplan assist: the person cannot do it (no reward; the attribute leaves the belief)


def paper_step_reward(terminal: bool, bonus: int) -> int:
    """R(s, a) = +bonus (= P + n) on reaching the terminal state, else -1."""
    return bonus if terminal else -1


def basu_step_reward(kind: StepKind | str, terminal: bool, n_actions: int) -> int:
    """-1 per step (-10 for a repeat); the terminal step adds +A."""
    r = -10 if kind == StepKind.REPEAT else -1
    return r + n_actions if terminal else r


def percent(reward: float, maximum: float) -> float:
    """Reward as a percentage of the maximum achievable."""
    return 100.0 * reward / maximum


def lowest_reward_pct(task: str, max_reward: float, basu_max_reward: float) -> float:
    """The lowest reward % an episode can score: -A (every one of the A allowed steps wasted) over the
    maximum, from the two maxima a stored episode carries. Troubleshooting: max = P + n = A. Assembly:
    max - basu max = (P + n - k + 1) - (P - k) = n + 1, and A = P = n(n - 1)/2."""
    if str(task) == "assembly":
        n = max_reward - basu_max_reward - 1
        steps = n * (n - 1) / 2
    else:
        steps = max_reward
    return -100.0 * steps / max_reward if max_reward > 0 else -100.0
