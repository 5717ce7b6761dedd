"""Experiments: configs, the episode grid, executors, the runner and the results store (docs/design.md#grid).

    from causalplan.experiments import load_config, run_experiment
    summary = run_experiment(load_config("quick"), "results/quick.sqlite")

The public names are loaded when first used (PEP 562), as in :mod:`causalplan`: a worker process that imports
:mod:`causalplan.experiments.executors` to play episodes loads no config schema, runner or store (SQLAlchemy);
``from causalplan.experiments import Store`` loads what it names.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from causalplan.lazy import lazy_names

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


__getattr__, __dir__ = lazy_names(__name__, _PUBLIC, __all__)
