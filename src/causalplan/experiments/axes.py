"""Grid axes beyond object × task × fault × run: the causal model, α and β.

``causal_model:`` takes one spec, a list, or a mapping ``{task: spec or list}``
(:mod:`causalplan.objects.sources` lists the specs: expert, none, crowd, crowd:N, crowd#K,
aggregate, ensemble, chatgpt, llm:SPEC, FILE, FILE:LINE, attached names). ``alpha:`` and
``beta:`` take one value, a list, or ``{start, stop, step}`` (stop included, values rounded to
12 significant digits so 0.1 steps do not drift).

Which planners an axis multiplies: the causal model, α and β matter only to planners that use
the causal model (``PlannerInfo.uses_hcm``: greedy, llm+hcm, pomcp+hcm), so only those are
played once per value (α and β only where the planner declares the option and does not set it
itself). The others play once per cell, with the first value. Episodes of one (object, task,
fault, run) share their seed across every axis value: comparisons across values are paired.

Names: a swept planner's label gets `` α=0.8`` / `` β=0.5`` (when the axis has more than one
value); with more than one causal model per object and task the episode key gets the model's
id before the label (``wall_lamp/assembly/-/0/crowd#37/greedy``). Every stored episode carries
its axis values in the ``axes`` column (:func:`axes_of`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

from causalplan.errors import ConfigError
from causalplan.objects import Task
from causalplan.options import show

#: How labels name the swept options.
SYMBOL = {"alpha": "α", "beta": "β"}
#: Sweeps longer than this are refused (a typo in a step).
MAX_SWEEP = 1000


def _number(field: str, key: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ConfigError(f"{field}.{key}: must be a number, got {value!r}")
    try:
        number = float(value)
    except OverflowError:  # an integer past the floats
        number = math.inf
    if not math.isfinite(number):
        raise ConfigError(f"{field}.{key}: must be a finite number, got {show(value)}")
    return number


def tidy(x: float) -> float:
    """A float rounded to 12 significant digits (0.30000000000000004 → 0.3)."""
    return float(f"{x:.12g}")


def sweep_values(field: str, raw: Any) -> list[Any]:
    """The values of an ``alpha:`` / ``beta:`` entry: one value, a list, or ``{start, stop, step}``."""
    if isinstance(raw, dict):
        keys = set(raw)
        if keys != {"start", "stop", "step"}:
            missing = sorted({"start", "stop", "step"} - keys)
            extra = sorted(keys - {"start", "stop", "step"})
            what = f"missing {', '.join(missing)}" if missing else f"unknown key {', '.join(map(str, extra))}"
            raise ConfigError(f"{field}: a range is {{start, stop, step}} ({what})")
        start, stop, step = (_number(field, k, raw[k]) for k in ("start", "stop", "step"))
        if step <= 0:
            raise ConfigError(f"{field}.step: must be greater than 0, got {raw['step']!r}")
        if stop < start:
            raise ConfigError(f"{field}: stop {raw['stop']!r} is below start {raw['start']!r}")
        n = math.floor((stop - start) / step + 1e-9)
        if n + 1 > MAX_SWEEP:
            raise ConfigError(f"{field}: the range has {n + 1:,} values; at most {MAX_SWEEP:,}")
        return [tidy(start + i * step) for i in range(n + 1)]
    if isinstance(raw, list):
        if not raw:
            raise ConfigError(f"{field}: the list is empty")
        values = [tidy(v) if isinstance(v, float) else v for v in raw]
        for i, v in enumerate(values):
            if v in values[:i]:
                raise ConfigError(f"{field}[{i}]: {v!r} is listed twice")
        return values
    return [raw]


def causal_model_specs(raw: Any, tasks: Sequence[Task]) -> dict[Task, list[str]]:
    """``causal_model:`` as a list of specs per task (see the module docstring)."""
    if isinstance(raw, dict):
        out: dict[Task, list[str]] = {}
        for key in raw:
            try:
                Task(key)
            except ValueError:
                raise ConfigError(f"causal_model.{key}: not a task (assembly, troubleshooting)") from None
        for task in tasks:
            if str(task) not in raw:
                raise ConfigError(f"causal_model: no entry for the task {task} (the mapping is per task)")
            out[task] = _spec_list(f"causal_model.{task}", raw[str(task)])
        return out
    specs = _spec_list("causal_model", raw)
    return {task: specs for task in tasks}


def _spec_list(field: str, raw: Any) -> list[str]:
    items = raw if isinstance(raw, list) else [raw]
    if not items:
        raise ConfigError(f"{field}: the list is empty")
    out = []
    for i, item in enumerate(items):
        where = f"{field}[{i}]" if isinstance(raw, list) else field
        if not isinstance(item, str) or not item.strip():
            raise ConfigError(f"{where}: must be a causal-model spec (expert, none, crowd, crowd:N, crowd#K, …), got {item!r}")
        if item.strip() in out:
            raise ConfigError(f"{where}: {item.strip()!r} is listed twice")
        out.append(item.strip())
    return out


def format_value(v: Any) -> str:
    return f"{v:g}" if isinstance(v, float) else str(v)


def variant_label(label: str, axes: dict[str, Any]) -> str:
    """``llm+hcm α=0.8 β=0.5``: the label of a planner at swept values."""
    return label + "".join(f" {SYMBOL[k]}={format_value(v)}" for k, v in axes.items())


def axes_of(row: Mapping[str, Any]) -> dict[str, Any]:
    """The axis values of a stored episode row (``axes`` column; rows written before it: derived from
    the planner label, the causal model and the settings)."""
    stored = row.get("axes")
    if isinstance(stored, dict) and stored:
        return stored
    settings = row.get("planner_settings") or {}
    model = row.get("causal_model") or {}
    return {
        "planner": row.get("planner_label"),
        "causal_model": model.get("name") if isinstance(model, dict) else None,
        "alpha": settings.get("alpha"),
        "beta": settings.get("beta"),
        "evolve": bool(settings.get("evolve", False)),
        "episode_index": row.get("run_index"),
    }
