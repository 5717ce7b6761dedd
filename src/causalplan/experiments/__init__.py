"""Experiments: configs, the episode grid, executors, the runner and the results store (docs/design.md#grid).

    from causalplan.experiments import load_config, run_experiment
    summary = run_experiment(load_config("quick"), "results/quick.sqlite")
"""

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
