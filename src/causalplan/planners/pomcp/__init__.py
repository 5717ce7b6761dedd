"""POMCP baselines of Basu et al. (2025) with a numba-compiled search (docs/design.md#pomcp).

``pomcp`` plans from the uninformative prior, ``pomcp+hcm`` from the α prior of the
problem's causal model. Needs numba (``pip install 'causalplan[pomcp]'``).
"""

from __future__ import annotations

try:
    import numba  # noqa: F401
except ImportError as exc:  # pragma: no cover - depends on the environment
    raise ImportError("the POMCP planners need numba; install it with pip install 'causalplan[pomcp]'") from exc

from causalplan.planners.pomcp.planner import (
    POMCPPlanner,
    POMCPPolicy,
    kernels_cached,
    pomcp_hcm_planner,
    pomcp_planner,
    prior_probabilities,
    warm_kernels,
)

__all__ = ["POMCPPlanner", "POMCPPolicy", "kernels_cached", "pomcp_hcm_planner", "pomcp_planner", "prior_probabilities",
           "warm_kernels"]
