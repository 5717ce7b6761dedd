"""Expand an experiment into independent episode specs with deterministic seeds.

Episode key: ``object/task/fault/run/planner`` (fault ``-`` for assembly). The seed of an
episode is derived from the config seed and the key's cell part ``object/task/fault/run``
through :class:`numpy.random.SeedSequence` over a SHA-256 of the text, so it does not depend
on the executor, the worker, or the order episodes run in. Planners of the same cell share
the seed (common random numbers), which sharpens the paired comparisons of the report.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from causalplan.experiments.config import Experiment
from causalplan.objects import Task


@dataclass(frozen=True)
class EpisodeSpec:
    """Everything a worker needs to play one episode (picklable, no live objects)."""

    key: str
    object_ref: str
    object: str
    task: str
    fault: str | None
    run_index: int
    planner: str
    planner_label: str
    options: dict[str, Any] = field(hash=False)
    concurrency: str
    causal_model: str
    seed: int

    @property
    def cell(self) -> tuple[str, str, str | None, int]:
        """What pairs episodes of different planners: (object, task, fault, run)."""
        return (self.object, self.task, self.fault, self.run_index)


def episode_seed(config_seed: int, cell_key: str) -> int:
    """A 63-bit seed from the config seed and a stable hash of the cell key."""
    digest = hashlib.sha256(cell_key.encode("utf-8")).digest()
    words = [int.from_bytes(digest[i : i + 4], "little") for i in range(0, 16, 4)]
    ss = np.random.SeedSequence(entropy=config_seed, spawn_key=words)
    hi, lo = (int(x) for x in ss.generate_state(2, dtype=np.uint32))
    return ((hi << 32) | lo) & (2**63 - 1)


def expand(experiment: Experiment) -> list[EpisodeSpec]:
    """Every episode of the grid, in order object → task → fault → run → planner."""
    cfg = experiment.config
    specs: list[EpisodeSpec] = []
    for obj in experiment.objects:
        for task in cfg.tasks:
            faults: list[str | None] = (
                list(experiment.faults[obj.name]) if Task(task) is Task.TROUBLESHOOTING else [None]
            )
            for fault in faults:
                for run in range(cfg.runs):
                    cell = f"{obj.name}/{task}/{fault or '-'}/{run}"
                    seed = episode_seed(cfg.seed, cell)
                    for p in experiment.planners:
                        specs.append(
                            EpisodeSpec(
                                key=f"{cell}/{p.label}",
                                object_ref=obj.ref,
                                object=obj.name,
                                task=str(task),
                                fault=fault,
                                run_index=run,
                                planner=p.name,
                                planner_label=p.label,
                                options=p.options,
                                concurrency=p.concurrency,
                                causal_model=cfg.causal_model,
                                seed=seed,
                            )
                        )
    return specs
