"""Uniform over the actions not yet tried (docs/design.md#references): the no-knowledge reference."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from causalplan.planners.base import Decision
from causalplan.planners.record import Step
from causalplan.pomdp.problem import Problem, StepOutcome


class RandomPolicy:
    def __init__(self, problem: Problem, rng: np.random.Generator):
        self.problem = problem
        self.rng = rng
        self.untried = list(problem.attributes)

    def decide(self, history: Sequence[Step]) -> Decision:
        attr = self.untried[int(self.rng.integers(len(self.untried)))]
        return Decision(self.problem.action_for(attr))

    def observe(self, decision: Decision, outcome: StepOutcome) -> None:
        attr = decision.action.attribute
        if attr in self.untried:
            self.untried.remove(attr)


@dataclass
class RandomPlanner:
    name: str = "random"

    def start(self, problem: Problem, rng: np.random.Generator) -> RandomPolicy:
        return RandomPolicy(problem, rng)

    def settings(self) -> dict[str, Any]:
        return {}
