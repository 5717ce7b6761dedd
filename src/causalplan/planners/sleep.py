"""A synthetic planner for the scheduler and store benchmarks: random play after a fixed sleep.

Not a planner of the paper and not built in: :func:`register_sleep_planner` makes it known (``sleep``) in this
process and, through the run-time registrations, in the executors' workers. ``benchmarks/scale_sim.py`` and
the tests use it to play episodes of a known duration through the real runner, leases and store, so that many
workers fit on a few cores (a sleeping worker takes no CPU). Its results are those of ``random`` with the same
seed: a grid of it gives the same rows whatever the worker count.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np
from pydantic import Field

from causalplan.options import Options
from causalplan.planners.random_planner import RandomPlanner, RandomPolicy
from causalplan.pomdp.problem import Problem

#: The name the synthetic planner is registered by.
SLEEP_PLANNER = "sleep"


class SleepOptions(Options):
    episode_s: float = Field(0.5, ge=0.0, le=3600.0, description="Seconds each episode sleeps before it is played.")


@dataclass
class SleepPlanner(RandomPlanner):
    """Random play, after ``episode_s`` seconds of sleep at the start of each episode."""

    name: str = SLEEP_PLANNER
    episode_s: float = 0.5

    def start(self, problem: Problem, rng: np.random.Generator) -> RandomPolicy:
        time.sleep(self.episode_s)
        return super().start(problem, rng)

    def settings(self) -> dict[str, Any]:
        return {"episode_s": self.episode_s}


def make_sleep_planner(**options: Any) -> SleepPlanner:
    return SleepPlanner(episode_s=SleepOptions.validated(f"planner {SLEEP_PLANNER}", options).episode_s)


def register_sleep_planner() -> None:
    """Make planner ``sleep`` known here and in the workers of the executors started after this call."""
    from causalplan.planners.registry import register_planner

    register_planner(SLEEP_PLANNER, "causalplan.planners.sleep:make_sleep_planner", options=SleepOptions,
                     description="Synthetic: random play after a fixed sleep (benchmarks and tests only).")
