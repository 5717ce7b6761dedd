"""causalplan: plan object assembly and troubleshooting with an LLM augmented by a human
causal model (Frontiers in AI, 2025), compared with POMCP planners (Basu et al., 2025)."""

from causalplan.errors import CausalplanError
from causalplan.objects import Attribute, CausalModel, ObjectModel, Task, list_objects, load_object
from causalplan.planners import expected_task_reward, make_planner, planner_names, run_episode
from causalplan.planners.record import EpisodeRecord
from causalplan.pomdp import (
    FactoredBelief,
    Problem,
    assembly_problem,
    make_problems,
    troubleshooting_problem,
)

__version__ = "0.1.0"

__all__ = [
    "Attribute",
    "CausalModel",
    "CausalplanError",
    "EpisodeRecord",
    "FactoredBelief",
    "ObjectModel",
    "Problem",
    "Task",
    "__version__",
    "assembly_problem",
    "expected_task_reward",
    "list_objects",
    "load_object",
    "make_planner",
    "make_problems",
    "planner_names",
    "run_episode",
    "troubleshooting_problem",
]
