"""Knows the hidden truth: acts only on true attributes (docs/design.md#references). Scores the maximum."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from causalplan.planners.base import Decision
from causalplan.planners.record import Step
from causalplan.pomdp.problem import Problem, StepOutcome


class OraclePolicy:
    def __init__(self, problem: Problem):
        self.problem = problem
        self.todo = [a for a in problem.attributes if a in problem.truth]

    def decide(self, history: Sequence[Step]) -> Decision:
        return Decision(self.problem.action_for(self.todo[0]))

    def observe(self, decision: Decision, outcome: StepOutcome) -> None:
        if decision.action.attribute in self.todo:
            self.todo.remove(decision.action.attribute)


@dataclass
class OraclePlanner:
    name: str = "oracle"

    def start(self, problem: Problem, rng: np.random.Generator) -> OraclePolicy:
        return OraclePolicy(problem)

    def settings(self) -> dict[str, Any]:
        return {}
