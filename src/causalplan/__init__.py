"""causalplan: plan object assembly and troubleshooting with an LLM augmented by a human
causal model (Frontiers in AI, 2025), compared with POMCP planners (Basu et al., 2025).

The public names are loaded when first used (PEP 562): ``import causalplan`` (and so every
``causalplan.*`` module, the command line's entry point first) costs no import of numpy, the
objects or the planners; ``from causalplan import load_object`` loads what it names.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from causalplan.lazy import lazy_names

if TYPE_CHECKING:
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

#: Each public name and the module it is loaded from.
_PUBLIC: dict[str, str] = {
    "CausalplanError": "causalplan.errors",
    **dict.fromkeys(["Attribute", "CausalModel", "ObjectModel", "Task", "list_objects", "load_object"],
                    "causalplan.objects"),
    **dict.fromkeys(["expected_task_reward", "make_planner", "planner_names", "run_episode"], "causalplan.planners"),
    "EpisodeRecord": "causalplan.planners.record",
    **dict.fromkeys(["FactoredBelief", "Problem", "assembly_problem", "make_problems", "troubleshooting_problem"],
                    "causalplan.pomdp"),
}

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


__getattr__, __dir__ = lazy_names(__name__, _PUBLIC, __all__)
