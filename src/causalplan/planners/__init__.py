"""Planners: greedy, random and oracle references here; LLM, hybrid and POMCP in their modules."""

from causalplan.planners.base import Decision, Planner, Policy
from causalplan.planners.closed_form import ExpectedReward, expected_reward, expected_task_reward
from causalplan.planners.greedy import GreedyPlanner
from causalplan.planners.oracle import OraclePlanner
from causalplan.planners.random_planner import RandomPlanner
from causalplan.planners.record import EpisodeRecord, Step
from causalplan.planners.registry import PlannerInfo, make_planner, planner_info, planner_names, register_planner
from causalplan.planners.run import run_episode

__all__ = [
    "Decision",
    "EpisodeRecord",
    "ExpectedReward",
    "GreedyPlanner",
    "OraclePlanner",
    "Planner",
    "PlannerInfo",
    "Policy",
    "RandomPlanner",
    "Step",
    "expected_reward",
    "expected_task_reward",
    "make_planner",
    "planner_info",
    "planner_names",
    "register_planner",
    "run_episode",
]
