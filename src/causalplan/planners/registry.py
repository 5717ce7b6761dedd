"""Planner names → factories. Heavy planners (LLM, POMCP) are imported only when asked for."""

from __future__ import annotations

import importlib
from typing import Any

from causalplan.errors import ConfigError, UnknownPlannerError
from causalplan.planners.base import Planner

#: name -> "module:callable"; the callable takes keyword options and returns a Planner.
PLANNERS: dict[str, str] = {
    "greedy": "causalplan.planners.greedy:GreedyPlanner",
    "random": "causalplan.planners.random_planner:RandomPlanner",
    "oracle": "causalplan.planners.oracle:OraclePlanner",
    "llm": "causalplan.planners.llm:LLMPlanner",
    "llm+hcm": "causalplan.planners.hybrid:HybridPlanner",
    "pomcp": "causalplan.planners.pomcp:pomcp_planner",
    "pomcp+hcm": "causalplan.planners.pomcp:pomcp_hcm_planner",
}


def register_planner(name: str, target: str) -> None:
    """Make ``name`` available to :func:`make_planner`; ``target`` is ``"module:callable"``."""
    PLANNERS[name] = target


def planner_names() -> list[str]:
    return list(PLANNERS)


def make_planner(name: str, **options: Any) -> Planner:
    """Build a planner by name, e.g. ``make_planner("greedy", prior="none")``."""
    try:
        target = PLANNERS[name]
    except KeyError:
        raise UnknownPlannerError(f"unknown planner {name!r}; choose one of {', '.join(PLANNERS)}") from None
    module, _, attr = target.partition(":")
    try:
        factory = getattr(importlib.import_module(module), attr)
    except ImportError as exc:
        raise ConfigError(f"planner {name!r} is not available: {exc}") from None
    try:
        planner: Planner = factory(**options)
    except TypeError as exc:
        raise ConfigError(f"planner {name!r}: {exc}") from None
    return planner
