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
from pathlib import Path
from typing import Any

from causalplan.experiments.grid import EpisodeSpec
from causalplan.objects import load_object
from causalplan.planners.base import Planner
from causalplan.planners.registry import make_planner
from causalplan.planners.run import run_episode
from causalplan.pomdp import make_problems
from causalplan.pomdp.problem import Problem
from causalplan.pomdp.trajectory import EpisodeResult

_PLANNERS: dict[str, Planner] = {}


def _planner(spec: EpisodeSpec) -> Planner:
    key = json.dumps([spec.planner, spec.options], sort_keys=True)
    planner = _PLANNERS.get(key)
    if planner is None:
        planner = _PLANNERS[key] = make_planner(spec.planner, **spec.options)
    return planner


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


@functools.cache
def provenance() -> dict[str, Any]:
    """Package versions, interpreter, platform and git commit of this process."""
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


def token_counts(result: EpisodeResult) -> tuple[int, int]:
    """Prompt and completion tokens summed over the steps' ``info["llm"]`` entries."""
    prompt = completion = 0
    for step in result.steps:
        llm = step.info.get("llm") if isinstance(step.info, dict) else None
        calls = llm if isinstance(llm, list) else [llm] if isinstance(llm, dict) else []
        for call in calls:
            if isinstance(call, dict):
                prompt += int(call.get("prompt_tokens") or 0)
                completion += int(call.get("completion_tokens") or 0)
    return prompt, completion


def llm_latency(trajectory: list[dict[str, Any]]) -> float:
    """Seconds spent in LLM calls, from the steps' ``info["llm"]["latency_s"]``."""
    total = 0.0
    for step in trajectory:
        llm = (step.get("info") or {}).get("llm")
        calls = llm if isinstance(llm, list) else [llm] if isinstance(llm, dict) else []
        total += sum(float(c.get("latency_s") or 0.0) for c in calls if isinstance(c, dict))
    return total


@functools.lru_cache(maxsize=256)
def _problem(object_ref: str, task: str, fault: str | None, causal_model: str) -> Problem:
    """Problems are immutable (the environment holds an episode's state), so workers reuse them."""
    obj = load_object(object_ref)
    (problem,) = make_problems(obj, task, [fault] if fault else None, causal_model)
    return problem


def _trajectory(result: EpisodeResult) -> list[dict[str, Any]]:
    """The steps as JSON values (the JSON round trip also copies every decision log)."""
    steps = [
        {"step": s.step, "action": s.action, "attribute": s.attribute, "kind": s.kind, "observation": s.observation,
         "reward": s.reward, "basu_reward": s.basu_reward, "info": s.info}
        for s in result.steps
    ]
    return list(json.loads(json.dumps(steps, default=_json_default)))


def play_spec(spec: EpisodeSpec) -> dict[str, Any]:
    """Play one grid episode (an :class:`EpisodeSpec`) with :func:`~causalplan.planners.run.run_episode`
    and return its store record (a JSON-ready dict)."""
    problem = _problem(spec.object_ref, spec.task, spec.fault, spec.causal_model)
    planner = _planner(spec)
    result = run_episode(problem, planner, spec.seed)
    prompt, completion = token_counts(result)
    trajectory = _trajectory(result)
    record = {
        "steps": result.n_steps,
        "terminal": result.terminal,
        "reward": result.reward,
        "max_reward": result.max_reward,
        "reward_pct": result.reward_pct,
        "basu_reward": result.basu_reward,
        "basu_max_reward": result.basu_max_reward,
        "basu_reward_pct": result.basu_reward_pct,
    }
    return {
        "episode_key": spec.key,
        "object": spec.object,
        "task": spec.task,
        "planner": spec.planner,
        "planner_label": spec.planner_label,
        "fault": spec.fault,
        "run_index": spec.run_index,
        "seed": spec.seed,
        "steps": record["steps"],
        "terminal": bool(record["terminal"]),
        "reward": record["reward"],
        "max_reward": record["max_reward"],
        "reward_pct": record["reward_pct"],
        "basu_reward": record["basu_reward"],
        "basu_max_reward": record["basu_max_reward"],
        "basu_reward_pct": record["basu_reward_pct"],
        "trajectory": trajectory,
        "prompt_tokens": prompt,
        "completion_tokens": completion,
        "elapsed_s": result.elapsed_s,
        "planner_s": result.planner_s,
        "llm_s": llm_latency(trajectory),
        "planner_settings": json.loads(json.dumps(planner.settings(), default=_json_default)),
        "provenance": provenance(),
    }


def _json_default(value: Any) -> Any:
    """Numpy scalars and other odd values in decision logs become plain JSON."""
    if hasattr(value, "item"):
        return value.item()
    if isinstance(value, (set, frozenset, tuple)):
        return list(value)
    return str(value)
