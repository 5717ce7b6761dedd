"""Planners with the faults the plugin checker (causalplan.planners.check) must find, registered at run time by
tests/planners/test_plugin_check.py (importable by the fresh interpreter of its second play: this folder is on
sys.path, which the checker hands on)."""

from __future__ import annotations

import random
from collections.abc import Sequence
from typing import Any

import numpy as np
from pydantic import ConfigDict, Field

from causalplan.options import Options
from causalplan.planners.base import Decision
from causalplan.planners.record import Step
from causalplan.pomdp.actions import Action
from causalplan.pomdp.problem import Problem, StepOutcome


class Untried:
    """A policy acting on each attribute once, in the order ``order`` gives; ``log`` is its decision log."""

    def __init__(self, problem: Problem, order: list[Any], log: Any = None, action: Any = None):
        self.problem = problem
        self.order = order
        self.log = log
        self.action = action

    def decide(self, history: Sequence[Step]) -> Decision:
        att = self.order[len(history) % len(self.order)]
        action = self.action if self.action is not None else self.problem.action_for(att)
        return Decision(action, self.log if self.log is not None else {})

    def observe(self, decision: Decision, outcome: StepOutcome) -> None:
        pass


class Base:
    name = "base"

    def __init__(self, **options: Any):
        self.options = options

    def settings(self) -> dict[str, Any]:
        return dict(self.options)


class GlobalRandom(Base):
    """Draws its order from the global random module (unseeded): each process plays otherwise."""

    def start(self, problem: Problem, rng: np.random.Generator) -> Untried:
        order = list(problem.attributes)
        random.shuffle(order)
        return Untried(problem, order)


class SetOrder(Base):
    """Acts in a set's order: the same within a process, another under another PYTHONHASHSEED."""

    def start(self, problem: Problem, rng: np.random.Generator) -> Untried:
        return Untried(problem, list(set(problem.attributes)))


class Hallucinating(Base):
    """Acts on a part the object does not have."""

    def start(self, problem: Problem, rng: np.random.Generator) -> Untried:
        return Untried(problem, list(problem.attributes), action=Action("Replace", ("Flux_capacitor",)))


class Stringly(Base):
    """Returns its action as text."""

    def start(self, problem: Problem, rng: np.random.Generator) -> Untried:
        return Untried(problem, list(problem.attributes), action="Replace(Cord)")


class SetSettings(Base):
    """Its settings hold a set (stored as its str)."""

    def settings(self) -> dict[str, Any]:
        return {"parts": {"Cord", "Lightbulb"}}

    def start(self, problem: Problem, rng: np.random.Generator) -> Untried:
        return Untried(problem, list(problem.attributes))


class NumpyLog(Base):
    """Logs a numpy integer in each decision (a record JSON cannot hold)."""

    def start(self, problem: Problem, rng: np.random.Generator) -> Untried:
        return Untried(problem, list(problem.attributes), log={"index": np.int64(3)})


class Good(Base):
    """Acts on the attributes in the problem's order: nothing for the checker to find."""

    def start(self, problem: Problem, rng: np.random.Generator) -> Untried:
        return Untried(problem, list(problem.attributes))


class LooseOptions(Options):
    """Takes any option (extra allowed): a typo is played."""

    model_config = ConfigDict(extra="allow")
    depth: int = Field(3, ge=1, description="How deep.")


def untyped(depth=3):  # type: ignore[no-untyped-def]  # a bare factory: depth takes any value
    return Good(depth=depth)


def sloppy_llm(**options: Any) -> Any:
    """The llm planner, its response cache rebuilt without the backend's options and plugin in the key."""
    from causalplan.llm.backends.registry import resolve_spec
    from causalplan.llm.resolve import wrap_backend
    from causalplan.planners.llm import LLMPlanner

    planner = LLMPlanner(name="sloppy", **options)
    planner.backend = wrap_backend(resolve_spec(options["llm"]).backend, cache=True, cache_path=options["cache_path"])
    return planner
