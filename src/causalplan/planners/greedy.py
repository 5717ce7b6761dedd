"""Greedy on the factored belief (docs/design.md#belief): act on the attribute of highest belief.

With the HCM prior (α for attributes in the causal model, 1 - α otherwise) and only
filtering as update, this is the paper's Greedy_π(B(h, HCM)) played on its own. For
troubleshooting with one fault it is Bayes-optimal when the prior is right, so it is the
ceiling to beat without extra knowledge (see :mod:`causalplan.planners.closed_form`).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from causalplan.planners.base import Decision
from causalplan.planners.evolve import evolved_prior
from causalplan.planners.options import GreedyOptions
from causalplan.planners.record import GreedyLog, Step
from causalplan.pomdp.belief import TIE_BREAKERS, FactoredBelief, prior
from causalplan.pomdp.problem import Problem, StepOutcome


def initial_belief(problem: Problem, prior_kind: str, alpha: float, evolve_weight: float | None = None) -> FactoredBelief:
    """B_0: the HCM prior (α / 1 - α) or the uninformative one (0.5); with ``evolve_weight`` (an
    evolving planner) and an evolved causal model, its posterior means (:mod:`causalplan.planners.evolve`)."""
    if evolve_weight is not None and prior_kind == "hcm":
        evolved = evolved_prior(problem, alpha, evolve_weight)
        if evolved is not None:
            return FactoredBelief(evolved)
    return FactoredBelief(prior(problem.attributes, problem.hcm_attributes(), prior_kind, alpha))


class GreedyPolicy:
    def __init__(self, problem: Problem, belief: FactoredBelief, rng: np.random.Generator, tie_break: str):
        self.problem = problem
        self.belief = belief
        self.rng = rng
        self.tie_break = TIE_BREAKERS[tie_break]

    def decide(self, history: Sequence[Step]) -> Decision:
        attr = self.belief.greedy(self.rng, self.tie_break)
        return Decision(self.problem.action_for(attr), GreedyLog(belief=self.belief[attr], filtered=attr.label))

    def observe(self, decision: Decision, outcome: StepOutcome) -> None:
        self.belief.filter(decision.action.attribute)


class GreedyPlanner:
    """Options: :class:`~causalplan.planners.options.GreedyOptions` (prior, alpha, tie_break)."""

    name = "greedy"

    def __init__(self, **options: Any) -> None:
        o = GreedyOptions.validated(f"planner {self.name}", options)
        self.prior: str = o.prior
        self.alpha: float = o.alpha
        self.tie_break: str = o.tie_break
        self.evolve: bool = o.evolve
        self.evolve_weight: float = o.evolve_weight

    def start(self, problem: Problem, rng: np.random.Generator) -> GreedyPolicy:
        weight = self.evolve_weight if self.evolve else None
        return GreedyPolicy(problem, initial_belief(problem, self.prior, self.alpha, weight), rng, self.tie_break)

    def settings(self) -> dict[str, Any]:
        evolve = {"evolve": True, "evolve_weight": self.evolve_weight} if self.evolve else {}
        return {"prior": self.prior, "alpha": self.alpha, "tie_break": self.tie_break, **evolve}
