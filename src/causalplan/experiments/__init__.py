"""Experiments: configs, the episode grid, executors, the runner and the results store (docs/design.md#grid).

    from causalplan.experiments import load_config, run_experiment
    summary = run_experiment(load_config("quick"), "results/quick.sqlite")

The public names are loaded when first used (PEP 562), as in :mod:`causalplan`: a worker process that imports
:mod:`causalplan.experiments.executors` to play episodes loads no config schema, runner or store (SQLAlchemy);
``from causalplan.experiments import Store`` loads what it names.
"""

from __future__ import annotations

import importlib
import importlib.util
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from causalplan.experiments.config import (
        Experiment,
        ExperimentConfig,
        PlannerSpec,
        list_presets,
        load_config,
        preset_path,
        validate_config,
    )
    from causalplan.experiments.executors import EpisodeError, LocalExecutor, make_executor
    from causalplan.experiments.grid import EpisodeSpec, episode_seed, expand
    from causalplan.experiments.ray_executor import RayExecutor
    from causalplan.experiments.runner import RunSummary, run_experiment
    from causalplan.experiments.store import MIGRATIONS, VOLATILE_COLUMNS, Store, comparable
    from causalplan.run_options import RunOptions

#: Each public name and the module it is loaded from.
_PUBLIC: dict[str, str] = {
    **dict.fromkeys(["Experiment", "ExperimentConfig", "PlannerSpec", "list_presets", "load_config", "preset_path",
                     "validate_config"], "causalplan.experiments.config"),
    **dict.fromkeys(["EpisodeError", "LocalExecutor", "make_executor"], "causalplan.experiments.executors"),
    **dict.fromkeys(["EpisodeSpec", "episode_seed", "expand"], "causalplan.experiments.grid"),
    "RayExecutor": "causalplan.experiments.ray_executor",
    **dict.fromkeys(["RunSummary", "run_experiment"], "causalplan.experiments.runner"),
    **dict.fromkeys(["MIGRATIONS", "VOLATILE_COLUMNS", "Store", "comparable"], "causalplan.experiments.store"),
    "RunOptions": "causalplan.run_options",
}

__all__ = [
    "MIGRATIONS",
    "VOLATILE_COLUMNS",
    "EpisodeError",
    "EpisodeSpec",
    "Experiment",
    "ExperimentConfig",
    "LocalExecutor",
    "PlannerSpec",
    "RayExecutor",
    "RunOptions",
    "RunSummary",
    "Store",
    "comparable",
    "episode_seed",
    "expand",
    "list_presets",
    "load_config",
    "make_executor",
    "preset_path",
    "run_experiment",
    "validate_config",
]


def __getattr__(name: str) -> Any:
    """A public name, imported from its module on first use (and kept); a submodule as an attribute."""
    module = _PUBLIC.get(name)
    if module is not None:
        value = getattr(importlib.import_module(module), name)
        globals()[name] = value
        return value
    if not name.startswith("_") and importlib.util.find_spec(f"{__name__}.{name}") is not None:
        return importlib.import_module(f"{__name__}.{name}")
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted({*globals(), *__all__})
