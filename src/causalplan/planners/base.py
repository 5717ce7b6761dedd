"""The planner interface every planner implements (reference, LLM, hybrid, POMCP).

A :class:`Planner` is a configured algorithm; ``start`` gives a fresh :class:`Policy` for
one episode. The episode loop (:func:`causalplan.planners.run.run_episode`) asks the policy
to ``decide`` on an action, executes it, and reports the outcome with ``observe``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np

from causalplan.pomdp.actions import AnyAction
from causalplan.pomdp.problem import Problem, StepOutcome
from causalplan.pomdp.trajectory import Step


@dataclass
class Decision:
    """The action a policy chose, and what it wants logged about the choice."""

    action: AnyAction
    info: dict[str, Any] = field(default_factory=dict)


@runtime_checkable
class Policy(Protocol):
    def decide(self, history: Sequence[Step]) -> Decision:
        """The next action given the history of executed steps."""
        ...

    def observe(self, decision: Decision, outcome: StepOutcome) -> None:
        """Learn the outcome of the executed decision (filter the belief, update a tree...)."""
        ...


@runtime_checkable
class Planner(Protocol):
    @property
    def name(self) -> str:
        """The name under which results are stored (``greedy``, ``llm+hcm``...)."""
        ...

    def start(self, problem: Problem, rng: np.random.Generator) -> Policy:
        """A fresh policy for one episode; all its randomness comes from ``rng``."""
        ...

    def settings(self) -> dict[str, Any]:
        """The planner's configuration, stored with every result."""
        ...
