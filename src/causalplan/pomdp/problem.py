"""What the two POMDPs share: a problem instance (object, task, hidden truth) and its environment.

Both tasks act on attributes: one action per attribute, success iff the attribute is in
the hidden truth (the true connections, or the one fault), terminal once every true
attribute has been acted on. The task modules (:mod:`.assembly`, :mod:`.troubleshooting`)
define the actions, truth and step limit; :mod:`.problems` builds the problems of an experiment cell.
This module imports none of them: they build on it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

from causalplan.objects.attribute import Attribute, Task
from causalplan.objects.causal_model import CausalModel
from causalplan.objects.object_model import ObjectModel
from causalplan.pomdp.actions import Action, AnyAction, InvalidAction
from causalplan.pomdp.reward import StepKind, basu_step_reward, paper_step_reward


@dataclass(frozen=True)
class Problem:
    """One episode's POMDP: the object, the task, the hidden truth, and the HCM planners may use.

    ``truth`` is the set of attributes present in the true state. ``causal_model`` is the
    human causal model given to planners that use one (the object's expert model unless
    another is chosen); planners without a prior ignore it.
    """

    object: ObjectModel
    task: Task
    truth: frozenset[Attribute]
    causal_model: CausalModel
    fault: Attribute | None = None

    # ----- sizes ------------------------------------------------------------------
    @property
    def n_parts(self) -> int:
        return self.object.n_parts

    @property
    def n_pairs(self) -> int:
        return self.object.n_pairs

    @cached_property
    def attributes(self) -> tuple[Attribute, ...]:
        return self.object.attributes(self.task)

    @cached_property
    def attribute_index(self) -> dict[Attribute, int]:
        return {a: i for i, a in enumerate(self.attributes)}

    @property
    def n_actions(self) -> int:
        """A: P for assembly, P + n for troubleshooting."""
        return len(self.attributes)

    @property
    def step_limit(self) -> int:
        """P steps for assembly, P + n for troubleshooting (= A for both)."""
        return self.n_actions

    @property
    def terminal_bonus(self) -> int:
        """The paper's terminal reward, P + n, for both tasks."""
        return self.n_pairs + self.n_parts

    @property
    def max_reward(self) -> int:
        """Paper reward of an oracle: (P + n) - (k - 1)."""
        return self.terminal_bonus - (len(self.truth) - 1)

    @property
    def basu_max_reward(self) -> int:
        """Basu et al. reward of an oracle: A - k."""
        return self.n_actions - len(self.truth)

    # ----- actions ----------------------------------------------------------------
    def action_for(self, attribute: Attribute) -> Action:
        raise NotImplementedError

    @cached_property
    def actions(self) -> tuple[Action, ...]:
        return tuple(self.action_for(a) for a in self.attributes)

    @property
    def verbs(self) -> tuple[str, ...]:
        raise NotImplementedError

    def hcm_attributes(self) -> frozenset[Attribute]:
        """Attributes of this task that the causal model marks."""
        return frozenset(a for a in self.causal_model.attributes if a in self.attribute_index)

    def describe(self) -> str:
        truth = self.fault.label if self.fault else f"{len(self.truth)} connections"
        return f"{self.object.name} {self.task} ({truth})"


@dataclass(frozen=True)
class StepOutcome:
    """What the environment returns for one step."""

    observation: bool
    kind: StepKind
    terminal: bool
    truncated: bool
    reward: int  # paper reward of this step
    basu_reward: int

    @property
    def done(self) -> bool:
        return self.terminal or self.truncated


@dataclass
class Environment:
    """The true state of one episode: which attributes were acted on, which succeeded."""

    problem: Problem
    tried: set[Attribute] = field(default_factory=set)
    found: set[Attribute] = field(default_factory=set)
    steps: int = 0

    @property
    def terminal(self) -> bool:
        return self.found >= self.problem.truth

    @property
    def done(self) -> bool:
        return self.terminal or self.steps >= self.problem.step_limit

    def kind_of(self, action: AnyAction) -> StepKind:
        """NEW, REPEAT (acted on before) or INVALID (not an action of this object and task)."""
        p = self.problem
        if isinstance(action, InvalidAction) or action.attribute not in p.attribute_index:
            return StepKind.INVALID
        if action.verb != p.action_for(action.attribute).verb:
            return StepKind.INVALID
        return StepKind.REPEAT if action.attribute in self.tried else StepKind.NEW

    def step(self, action: AnyAction) -> StepOutcome:
        """Apply one action. Invalid or repeated actions are wasted steps (observation failure)."""
        if self.done:
            raise RuntimeError("the episode is over; start a new Environment")
        p = self.problem
        self.steps += 1
        kind = self.kind_of(action)
        observation = False
        if kind == StepKind.NEW:
            attr = action.attribute
            assert attr is not None
            self.tried.add(attr)
            if attr in p.truth:
                observation = True
                self.found.add(attr)
        terminal = observation and self.terminal
        truncated = not terminal and self.steps >= p.step_limit
        return StepOutcome(
            observation=observation,
            kind=kind,
            terminal=terminal,
            truncated=truncated,
            reward=paper_step_reward(terminal, p.terminal_bonus),
            basu_reward=basu_step_reward(kind, terminal, p.n_actions),
        )

