"""Play one episode spec in a worker and turn the result into a store record.

Workers keep their planners between episodes (a planner is a configuration; every episode
gets a fresh policy from ``planner.start``), so an embedded LLM is loaded once per worker.
"""

from __future__ import annotations

import functools
import importlib.metadata
import json
import platform
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from causalplan.errors import BudgetExhausted
from causalplan.experiments.budget import budget_stop_row, ensure_context
from causalplan.experiments.grid import EpisodeSpec
from causalplan.objects import CausalModel, ObjectModel, load_object
from causalplan.planners.base import Planner
from causalplan.planners.evolve import EvolvedModel
from causalplan.planners.registry import make_planner, plugin_distributions
from causalplan.planners.run import run_episode
from causalplan.pomdp import make_problems
from causalplan.pomdp.problem import Problem

_PLANNERS: dict[str, tuple[Planner, list[dict[str, str]]]] = {}


def _planner(spec: EpisodeSpec) -> tuple[Planner, list[dict[str, str]]]:
    """The spec's planner and the plugin distributions it uses (built once per worker)."""
    key = json.dumps([spec.planner, spec.options], sort_keys=True)
    found = _PLANNERS.get(key)
    if found is None:
        found = _PLANNERS[key] = (make_planner(spec.planner, **spec.options),
                                  plugin_distributions(spec.planner, spec.options))
    return found


def _version(dist: str) -> str | None:
    try:
        return importlib.metadata.version(dist)
    except importlib.metadata.PackageNotFoundError:
        return None


@functools.cache
def git_commit() -> str | None:
    """The commit of the source tree causalplan runs from (``+dirty`` if modified), if it is a checkout."""
    here = Path(__file__).resolve().parent
    try:
        commit = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=here, capture_output=True, text=True, timeout=5, check=True
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"],
            cwd=here, capture_output=True, text=True, timeout=5, check=True,
        ).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return None
    return commit + ("+dirty" if dirty else "") if commit else None


@functools.cache
def source_digest() -> str:
    """SHA-256 over causalplan's own source files: tells apart runs whose code differed even
    where git cannot (uncommitted or untracked files)."""
    import hashlib

    import causalplan

    root = Path(causalplan.__file__).resolve().parent
    h = hashlib.sha256()
    for path in sorted(root.rglob("*")):
        if path.is_file() and path.suffix in (".py", ".yaml") and "__pycache__" not in path.parts:
            h.update(str(path.relative_to(root)).encode())
            h.update(path.read_bytes())
    return h.hexdigest()[:16]


def provenance(plugins: list[dict[str, str]] | None = None) -> dict[str, Any]:
    """Package versions, interpreter, platform and git commit of this process, and the distributions
    (name, version) of the plugins the episode used (``plugins``:
    :func:`~causalplan.planners.registry.plugin_distributions`)."""
    return {**_process_provenance(), "plugins": list(plugins or [])}


@functools.cache
def _process_provenance() -> dict[str, Any]:
    import causalplan

    return {
        "causalplan": causalplan.__version__,
        "python": platform.python_version(),
        "numpy": _version("numpy"),
        "llama_cpp_python": _version("llama_cpp_python"),
        "openai": _version("openai"),
        "numba": _version("numba"),
        "platform": platform.platform(),
        "executable": sys.executable,
        "git_commit": git_commit(),
        "source_sha256": source_digest(),
    }


@functools.lru_cache(maxsize=64)
def _object(object_ref: str) -> ObjectModel:
    """Objects are immutable: loaded once per worker (a grid of many causal models misses the problem cache)."""
    return load_object(object_ref)


@functools.lru_cache(maxsize=256)
def episode_problem(object_ref: str, task: str, fault: str | None, causal_model: str | CausalModel) -> Problem:
    """Problems are immutable (the environment holds an episode's state), so workers reuse them.
    ``causal_model`` is the model itself (the grid resolves it), or a name the object knows."""
    obj = _object(object_ref)
    (problem,) = make_problems(obj, task, [fault] if fault else None, causal_model)
    return problem


def play_spec(spec: EpisodeSpec) -> dict[str, Any]:
    """Play one grid episode (an :class:`EpisodeSpec`) with :func:`~causalplan.planners.run.run_episode`
    and return its store row (:meth:`EpisodeRecord.to_row <causalplan.planners.record.EpisodeRecord.to_row>`)
    with the episode's axis values (column ``axes``); an episode whose next LLM request the budget refused
    returns :func:`~causalplan.experiments.budget.budget_stop_row` instead."""
    ensure_context(spec.llm_context)  # this process's LLM meter, budget and rate limits (once per run)
    problem = episode_problem(spec.object_ref, spec.task, spec.fault, spec.hcm if spec.hcm is not None else spec.causal_model)
    planner, plugins = _planner(spec)
    started = time.perf_counter()
    try:
        result = run_episode(problem, planner, spec.seed)
    except BudgetExhausted as exc:  # no result: the runner stops claiming and stores nothing for it
        return budget_stop_row(spec.key, str(exc), time.perf_counter() - started)
    record = result.model_copy(update={
        "episode_key": spec.key,
        "object": spec.object,
        "planner": spec.planner,
        "planner_label": spec.planner_label,
        "run_index": spec.run_index,
        "provenance": provenance(plugins),
    })
    row = record.to_row()
    axes = dict(spec.axes)
    if isinstance(spec.hcm, EvolvedModel):
        axes["evolved_from"] = spec.hcm.episodes  # how many earlier episodes of its chain the model learnt from
    row["axes"] = axes or None
    return row
