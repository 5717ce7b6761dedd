"""The assembly and troubleshooting POMDPs as Gymnasium environments.

``causalplan/Assembly-v0`` and ``causalplan/Troubleshooting-v0`` (registered by ``import causalplan.gym``)
wrap :class:`causalplan.pomdp.problem.Environment`: its rules, observations and both per-step rewards are
used as they are, nothing is reimplemented here.

Action space
    ``Discrete(A)``: action ``i`` acts on ``problem.attributes[i]`` — every pair of parts (assembly:
    ``Connect(a, b)``), then every part (troubleshooting: ``Inspect_and_correct_if_necessary(a, b)`` for a
    pair, ``Replace(a)`` for a part). ``env.unwrapped.attribute_labels`` names them. Acting on an attribute
    already tried is allowed: a wasted step (observation failure), as in the paper.
Observation space
    ``Dict({"last": Discrete(3), "tried": MultiBinary(A)})``: ``last`` is the outcome of the last step,
    0 = none (just reset), 1 = failure, 2 = success; ``tried[i]`` is 1 once attribute ``i`` was acted on
    (int8). It is a POMDP: which tried attributes succeeded is only in the sequence of ``last`` values.
Info
    ``action_mask`` (int8, 1 = not yet tried; pass it to ``env.action_space.sample(mask=...)``) and
    ``steps``, after every reset and step; after a step also ``action``, ``attribute``, ``kind``
    (``new`` / ``repeat`` / ``invalid``), ``paper_reward`` and ``basu_reward`` (that step's reward in
    both units, whichever the env returns).
Reward
    ``reward="paper"`` (default): −1 a step, +(P + n) on the terminal step. ``reward="basu"``: Basu et al.
    (2025), −1 a step, −10 a repeat, +A added on the terminal step.
Episode end
    ``terminated`` when every true connection is found / the fault is fixed; ``truncated`` at the step
    limit A (P for assembly, P + n for troubleshooting).
Reset
    ``reset(seed=...)`` seeds ``np_random``; troubleshooting with ``fault=None`` draws the episode's fault
    uniformly from the object's fault list with it. ``options={"fault": "Cord"}`` fixes one episode's fault.
    ``env.unwrapped.problem`` is the episode's :class:`~causalplan.pomdp.problem.Problem` (truth included).
Render
    ``render_mode="ansi"``: ``render()`` returns a text of the state.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, SupportsFloat

import gymnasium
import numpy as np
from gymnasium import spaces

from causalplan.errors import ConfigError, check_choice
from causalplan.limits import short_list
from causalplan.llm.elicit import elicited_model
from causalplan.objects import EXPERT, CausalModel, ObjectModel, Task, load_object
from causalplan.objects.sources import resolve_causal_model
from causalplan.pomdp.actions import Action, AnyAction, InvalidAction
from causalplan.pomdp.assembly import assembly_problem
from causalplan.pomdp.problem import Environment, Problem, StepOutcome
from causalplan.pomdp.troubleshooting import troubleshooting_problem

#: The rewards an env can return: the paper's, or Basu et al. (2025)'s.
REWARDS = ("paper", "basu")

#: Values of ``observation["last"]``.
LAST_NONE, LAST_FAILURE, LAST_SUCCESS = 0, 1, 2

Observation = dict[str, Any]


#: The keys ``reset(options=...)`` takes.
RESET_OPTIONS = ("fault",)


class CausalplanEnv(gymnasium.Env[Observation, np.int64]):
    """One object's assembly or troubleshooting POMDP (see the module docstring for the spaces)."""

    metadata = {"render_modes": ["ansi"], "render_fps": 4}  # noqa: RUF012 (Gymnasium's class attribute)

    def __init__(
        self,
        task: Task | str,
        object: str | Path | ObjectModel = "wall_lamp",
        fault: str | None = None,
        reward: str = "paper",
        causal_model: str | CausalModel = EXPERT,
        render_mode: str | None = None,
    ):
        check_choice("reward", reward, REWARDS)
        if render_mode is not None:
            check_choice("render_mode", render_mode, self.metadata["render_modes"])
        self.task = Task(task)
        self.object = object if isinstance(object, ObjectModel) else load_object(object)
        self.fault = self._checked_fault(fault)
        self.reward_kind = reward
        self.causal_model = (
            causal_model if isinstance(causal_model, CausalModel)
            else resolve_causal_model(self.object, self.task, causal_model, elicit=elicited_model)
        )
        self.render_mode = render_mode
        # a problem of this object and task: the attributes, A and the step limit do not depend on the fault
        self._template = self._problem(fault)
        self.attributes = self._template.attributes
        self.attribute_labels = tuple(a.label for a in self.attributes)
        n = len(self.attributes)
        self.action_space = spaces.Discrete(n)
        self.observation_space = spaces.Dict({"last": spaces.Discrete(3), "tried": spaces.MultiBinary(n)})
        self._env: Environment | None = None
        self._last = LAST_NONE
        self._last_action: AnyAction | None = None
        self._outcome: StepOutcome | None = None

    # ----- the episode's problem --------------------------------------------------
    def _checked_fault(self, fault: object) -> str | None:
        """``fault`` if it names a fault location (a label; checked as the problem is built), else a one-line ConfigError."""
        if fault is None:
            return None
        if self.task is Task.ASSEMBLY:
            raise ConfigError("assembly has no fault; give fault only for troubleshooting")
        if not isinstance(fault, str):
            labels = short_list(f.label for f in self.object.faults)
            raise ConfigError(f"fault {fault!r} is not the label of a fault location; use one of {labels}")
        return fault

    def _problem(self, fault: str | None) -> Problem:
        if self.task is Task.ASSEMBLY:
            return assembly_problem(self.object, self.causal_model)
        return troubleshooting_problem(self.object, fault or self.object.faults[0], self.causal_model)

    @property
    def problem(self) -> Problem:
        """The current episode's problem (object, task, hidden truth, causal model)."""
        if self._env is None:
            raise gymnasium.error.ResetNeeded("call reset() before using the environment")
        return self._env.problem

    # ----- Gymnasium API ----------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[Observation, dict[str, Any]]:
        super().reset(seed=seed)
        unknown = sorted(map(str, set(options or {}) - set(RESET_OPTIONS)))
        if unknown:
            raise ConfigError(f"reset option {unknown[0]!r} is unknown; the options are {', '.join(RESET_OPTIONS)}")
        fault = self._checked_fault((options or {}).get("fault", self.fault))
        if self.task is Task.TROUBLESHOOTING and fault is None:
            fault = self.object.faults[int(self.np_random.integers(len(self.object.faults)))].label
        self._env = Environment(self._problem(fault))
        self._last, self._last_action, self._outcome = LAST_NONE, None, None
        return self._observation(), self._info()

    def step(self, action: int | np.integer | AnyAction) -> tuple[Observation, SupportsFloat, bool, bool, dict[str, Any]]:
        """Act on attribute ``action`` (an index of the action space).

        An extension for the project's planners: ``action`` may also be a
        :class:`~causalplan.pomdp.actions.Action` or an :class:`~causalplan.pomdp.actions.InvalidAction` (an
        LLM's unparseable answer), which the environment scores as a wasted step.
        """
        env = self._env
        if env is None or env.done:
            raise gymnasium.error.ResetNeeded("the episode is over (or never started); call reset()")
        if isinstance(action, Action | InvalidAction):
            act: AnyAction = action
        else:
            if not self.action_space.contains(action):
                raise gymnasium.error.InvalidAction(f"action {action!r} is not in {self.action_space}")
            act = env.problem.actions[int(action)]
        outcome = env.step(act)
        self._last = LAST_SUCCESS if outcome.observation else LAST_FAILURE
        self._last_action, self._outcome = act, outcome
        reward = outcome.reward if self.reward_kind == "paper" else outcome.basu_reward
        attr = act.attribute
        info = self._info() | {
            "action": str(act),
            "attribute": attr.label if attr is not None else None,
            "kind": str(outcome.kind),
            "paper_reward": outcome.reward,
            "basu_reward": outcome.basu_reward,
        }
        return self._observation(), float(reward), outcome.terminal, outcome.truncated, info

    def render(self) -> str | None:
        if self.render_mode != "ansi":
            return None
        return self.text()

    # ----- views ------------------------------------------------------------------
    def tried_mask(self) -> np.ndarray:
        """int8, 1 for each attribute acted on in this episode."""
        tried = np.zeros(len(self.attributes), dtype=np.int8)
        if self._env is not None:
            index = self._env.problem.attribute_index
            for a in self._env.tried:
                tried[index[a]] = 1
        return tried

    def action_mask(self) -> np.ndarray:
        """int8, 1 for each attribute not yet acted on (Gymnasium's mask convention)."""
        return (1 - self.tried_mask()).astype(np.int8)

    def _observation(self) -> Observation:
        return {"last": self._last, "tried": self.tried_mask()}

    def _info(self) -> dict[str, Any]:
        return {"action_mask": self.action_mask(), "steps": self._env.steps if self._env else 0}

    def text(self) -> str:
        """The state as text: the task, the step count, the last step and every attribute tried."""
        obj, p = self.object, self._env.problem if self._env else self._template
        head = f"{obj.display_name} — {self.task}"
        if self.task is Task.TROUBLESHOOTING:
            head += f": {obj.problem}"
        lines = [head]
        if self._env is None:
            return "\n".join([*lines, "(not reset)"])
        env = self._env
        status = "terminated" if env.terminal else "truncated" if env.done else "running"
        lines.append(f"step {env.steps}/{p.step_limit} ({status})")
        if self._last_action is not None and self._outcome is not None:
            outcome = "success" if self._outcome.observation else "failure"
            extra = "" if self._outcome.kind == "new" else f", {self._outcome.kind}"
            lines.append(f"last: {self._last_action} -> {outcome}{extra}")
        tried = [a for a in p.attributes if a in env.tried]
        marks = [f"{a.label} {'+' if a in env.found else '-'}" for a in tried]
        lines.append(f"tried ({len(tried)}/{len(p.attributes)}): {', '.join(marks) or 'none'}")
        return "\n".join(lines)


def refuse_keywords(env_id: str, unknown: dict[str, object], allowed: tuple[str, ...]) -> None:
    """A keyword the environment does not take (``gymnasium.make(..., fault="Cord")`` for assembly):
    the project's one-line ConfigError naming it and what is allowed, not Python's TypeError."""
    if not unknown:
        return
    name = sorted(unknown)[0]
    hint = "; assembly has no fault (fault is for causalplan/Troubleshooting-v0)" if name == "fault" else ""
    raise ConfigError(f"{env_id}: unknown keyword {name!r}; use one of {', '.join(allowed)}{hint}")


class AssemblyEnv(CausalplanEnv):
    """``causalplan/Assembly-v0``: connect pairs of parts until every true connection is found."""

    def __init__(
        self,
        object: str | Path | ObjectModel = "wall_lamp",
        reward: str = "paper",
        causal_model: str | CausalModel = EXPERT,
        render_mode: str | None = None,
        **unknown: object,
    ):
        refuse_keywords("causalplan/Assembly-v0", unknown, ("object", "reward", "causal_model", "render_mode"))
        super().__init__(Task.ASSEMBLY, object, None, reward, causal_model, render_mode)


class TroubleshootingEnv(CausalplanEnv):
    """``causalplan/Troubleshooting-v0``: find and fix the one fault (drawn per episode if ``fault`` is None)."""

    def __init__(
        self,
        object: str | Path | ObjectModel = "wall_lamp",
        fault: str | None = None,
        reward: str = "paper",
        causal_model: str | CausalModel = EXPERT,
        render_mode: str | None = None,
        **unknown: object,
    ):
        refuse_keywords("causalplan/Troubleshooting-v0", unknown,
                        ("object", "fault", "reward", "causal_model", "render_mode"))
        super().__init__(Task.TROUBLESHOOTING, object, fault, reward, causal_model, render_mode)
