"""Trajectories: what an episode did, step by step, and its scores in both reward units."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from causalplan.pomdp.reward import StepKind, percent


@dataclass(frozen=True)
class Step:
    """One executed step. ``info`` holds the planner's decision log (e.g. the hybrid's case)."""

    step: int
    action: str
    attribute: str | None
    kind: StepKind
    observation: bool
    reward: int
    basu_reward: int
    info: dict[str, Any] = field(default_factory=dict)


@dataclass
class EpisodeResult:
    object: str
    task: str
    planner: str
    fault: str | None
    seed: int | None
    steps: list[Step]
    terminal: bool
    max_reward: int
    basu_max_reward: int
    elapsed_s: float = 0.0
    planner_s: float = 0.0

    @property
    def n_steps(self) -> int:
        return len(self.steps)

    @property
    def reward(self) -> int:
        """The paper's reward: (P + n) - (s - 1) if solved in s steps, else -s."""
        return sum(s.reward for s in self.steps)

    @property
    def basu_reward(self) -> int:
        return sum(s.basu_reward for s in self.steps)

    @property
    def reward_pct(self) -> float:
        return percent(self.reward, self.max_reward)

    @property
    def basu_reward_pct(self) -> float:
        return percent(self.basu_reward, self.basu_max_reward)

    def to_record(self, *, include_info: bool = True) -> dict[str, Any]:
        """A JSON-ready record of the episode (decision logs are shared, not copied)."""
        steps = [
            {
                "step": s.step,
                "action": s.action,
                "attribute": s.attribute,
                "kind": s.kind,
                "observation": s.observation,
                "reward": s.reward,
                "basu_reward": s.basu_reward,
                **({"info": s.info} if include_info else {}),
            }
            for s in self.steps
        ]
        return {
            "object": self.object,
            "task": self.task,
            "planner": self.planner,
            "fault": self.fault,
            "seed": self.seed,
            "steps": self.n_steps,
            "terminal": self.terminal,
            "actions": [s.action for s in self.steps],
            "reward": self.reward,
            "max_reward": self.max_reward,
            "reward_pct": self.reward_pct,
            "basu_reward": self.basu_reward,
            "basu_max_reward": self.basu_max_reward,
            "basu_reward_pct": self.basu_reward_pct,
            "elapsed_s": self.elapsed_s,
            "planner_s": self.planner_s,
            "trajectory": steps,
        }
