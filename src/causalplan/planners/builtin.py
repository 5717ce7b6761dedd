"""The built-in planners' declarations. Heavy planners (LLM, POMCP) are imported only when one is built: a
declaration names its factory as ``"module:callable"`` and imports nothing but the options models.
"""

from __future__ import annotations

from causalplan.planners.info import PlannerInfo
from causalplan.planners.options import GreedyOptions, HybridOptions, LLMOptions, NoOptions, POMCPHCMOptions, POMCPOptions

_LLM_DOC = "asks the LLM for the next action each step"

BUILTIN: tuple[PlannerInfo, ...] = (
    PlannerInfo("greedy", "causalplan.planners.greedy:GreedyPlanner", GreedyOptions,
                "Greedy on the factored belief: acts on the attribute of highest belief (the ceiling without extra knowledge).",
                uses_hcm=True),
    PlannerInfo("random", "causalplan.planners.random_planner:RandomPlanner", NoOptions,
                "Uniform over the actions not yet tried: the no-knowledge reference."),
    PlannerInfo("oracle", "causalplan.planners.oracle:OraclePlanner", NoOptions,
                "Knows the hidden truth and acts only on true attributes: the maximum.", oracle=True),
    PlannerInfo("llm", "causalplan.planners.llm:LLMPlanner", LLMOptions,
                "The paper's LLM planner (§3.2): the LLM's action, executed as is.", concurrency="backend", llm=True),
    PlannerInfo("llm+hcm", "causalplan.planners.hybrid:HybridPlanner", HybridOptions,
                "The paper's hybrid (§3.3): the LLM's suggestion weighed by the causal model through a factored belief.",
                concurrency="backend", llm=True, uses_hcm=True, baseline="llm"),
    PlannerInfo("pomcp", "causalplan.planners.pomcp:pomcp_planner", POMCPOptions,
                "POMCP of Basu et al. (2025) from the uninformative prior (numba).", requires=("numba",),
                warm="causalplan.planners.pomcp:warm_kernels"),
    PlannerInfo("pomcp+hcm", "causalplan.planners.pomcp:pomcp_hcm_planner", POMCPHCMOptions,
                "POMCP of Basu et al. (2025) from the causal-model prior α / 1 − α (numba).", uses_hcm=True,
                baseline="pomcp", requires=("numba",), warm="causalplan.planners.pomcp:warm_kernels"),
)
