"""Inference-time scaling: reward and tokens per step against k, per selection rule.

An LLM planner episode's k (option ``samples``) and rule (``selection``) are read from its stored
settings (absent: 1 and ``first``, the paper's step). At k = 1 the rules ``first``, ``vote`` and
``logprob`` are the same planner, so a k = 1 ``first`` cell is drawn as every one of those rules'
k = 1 point (``hcm`` at k = 1 is its own: B acts when the answer is not valid). A series is
(planner, rule) with at least two values of k; the figure has one row per object, reward % (mean
± 95 % t interval, cut to the possible range) on the left and LLM tokens per step on the right (the cost of each point).
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from causalplan.report.stats import MeanCI
from causalplan.report.tables import RewardGroup, fed

#: The rules whose k = 1 point is the ``first`` planner's.
SAME_AT_K1 = ("first", "vote", "logprob")


@dataclass(frozen=True)
class ScalingPoint:
    planner: str  # llm | llm+hcm (the registered name)
    selection: str
    object: str
    task: str
    k: int
    reward: MeanCI
    tokens_per_step: float


class _Point(RewardGroup):
    __slots__ = ("steps", "tokens")

    def __init__(self) -> None:
        super().__init__()
        self.steps = self.tokens = 0

    def add(self, row: Mapping[str, Any]) -> None:
        super().add(row)
        self.steps += int(row["steps"])
        self.tokens += int(row["prompt_tokens"]) + int(row["completion_tokens"])


class Scaling:
    """The scaling figure's points of episode rows added one at a time (:meth:`points`: :func:`scaling_points`'s);
    keeps each point's sums, not the rows."""

    def __init__(self) -> None:
        self.groups: dict[tuple[str, str, str, str, int], _Point] = defaultdict(_Point)

    def add(self, e: Mapping[str, Any]) -> None:
        s = e.get("planner_settings")
        if not isinstance(s, dict) or "llm" not in s:
            return
        k, rule = s.get("samples", 1), s.get("selection", "first")
        if not isinstance(k, int) or not isinstance(rule, str):
            return
        rules = SAME_AT_K1 if k == 1 and rule == "first" else (rule,)
        for r in rules:
            self.groups[(str(e.get("planner")), r, str(e["object"]), str(e["task"]), k)].add(e)

    def points(self) -> list[ScalingPoint]:
        ks: dict[tuple[str, str], set[int]] = defaultdict(set)
        for planner, rule, _, _, k in self.groups:
            ks[(planner, rule)].add(k)
        out = []
        for (planner, rule, obj, task, k), p in sorted(self.groups.items(), key=lambda kv: kv[0]):
            if len(ks[(planner, rule)]) < 2:
                continue
            out.append(ScalingPoint(planner, rule, obj, task, k, p.ci(), p.tokens / p.steps if p.steps else 0.0))
        return out


def scaling_points(episodes: Iterable[Mapping[str, Any]]) -> list[ScalingPoint]:
    """The points of the scaling figure from stored episode rows (no trajectories needed); empty when
    no (planner, rule) was played at two values of k."""
    return fed(Scaling(), episodes).points()


def scaling_rows(points: Sequence[ScalingPoint]) -> list[dict[str, Any]]:
    return [
        {"task": p.task, "object": p.object, "planner": p.planner, "selection": p.selection, "k": p.k,
         "episodes": p.reward.n, "reward_pct": round(p.reward.mean, 3),
         "ci_low": None if p.reward.n < 2 else round(p.reward.low, 3),
         "ci_high": None if p.reward.n < 2 else round(p.reward.high, 3),
         "tokens_per_step": round(p.tokens_per_step, 1)}
        for p in points
    ]
