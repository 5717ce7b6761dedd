"""The planner interface every planner implements (reference, LLM, hybrid, POMCP).

A :class:`Planner` is a configured algorithm; ``start`` gives a fresh :class:`Policy` for
one episode. The episode loop (:func:`causalplan.planners.run.run_episode`) asks the policy
to ``decide`` on an action, executes it, and reports the outcome with ``observe``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np

from causalplan.planners.record import DecisionLog, ExtraLog, NoLog, Step
from causalplan.pomdp.actions import AnyAction
from causalplan.pomdp.problem import Problem, StepOutcome


@dataclass
class Decision:
    """The action a policy chose, and its typed decision log (:mod:`causalplan.planners.record`;
    a plain mapping, e.g. from a third-party planner, is kept as an :class:`ExtraLog`)."""

    action: AnyAction
    info: DecisionLog = field(default_factory=NoLog)

    def __post_init__(self) -> None:
        if isinstance(self.info, Mapping):
            self.info = ExtraLog(values=dict(self.info))


@runtime_checkable
class Policy(Protocol):
    """One episode's decision maker. A policy with a factored belief exposes it as ``belief``
    (a :class:`~causalplan.pomdp.belief.FactoredBelief`): the episode record stores its prior once
    and each step's :class:`~causalplan.planners.record.BeliefChange`, from which the belief is replayed."""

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
