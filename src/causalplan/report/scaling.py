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
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from causalplan.report.stats import MeanCI
from causalplan.report.tables import reward_ci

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


def scaling_points(episodes: Sequence[dict[str, Any]]) -> list[ScalingPoint]:
    """The points of the scaling figure from stored episode rows (no trajectories needed); empty when
    no (planner, rule) was played at two values of k."""
    groups: dict[tuple[str, str, str, str, int], list[dict[str, Any]]] = defaultdict(list)
    for e in episodes:
        s = e.get("planner_settings")
        if not isinstance(s, dict) or "llm" not in s:
            continue
        k, rule = s.get("samples", 1), s.get("selection", "first")
        if not isinstance(k, int) or not isinstance(rule, str):
            continue
        rules = SAME_AT_K1 if k == 1 and rule == "first" else (rule,)
        for r in rules:
            groups[(str(e.get("planner")), r, str(e["object"]), str(e["task"]), k)].append(e)
    ks: dict[tuple[str, str], set[int]] = defaultdict(set)
    for planner, rule, _, _, k in groups:
        ks[(planner, rule)].add(k)
    out = []
    for (planner, rule, obj, task, k), rows in sorted(groups.items()):
        if len(ks[(planner, rule)]) < 2:
            continue
        steps = sum(int(r["steps"]) for r in rows)
        tokens = sum(int(r["prompt_tokens"]) + int(r["completion_tokens"]) for r in rows)
        out.append(ScalingPoint(planner, rule, obj, task, k, reward_ci(rows), tokens / steps if steps else 0.0))
    return out


def scaling_rows(points: Sequence[ScalingPoint]) -> list[dict[str, Any]]:
    return [
        {"task": p.task, "object": p.object, "planner": p.planner, "selection": p.selection, "k": p.k,
         "episodes": p.reward.n, "reward_pct": round(p.reward.mean, 3),
         "ci_low": None if p.reward.n < 2 else round(p.reward.low, 3),
         "ci_high": None if p.reward.n < 2 else round(p.reward.high, 3),
         "tokens_per_step": round(p.tokens_per_step, 1)}
        for p in points
    ]
