"""Expand an experiment into independent episode specs with deterministic seeds.

Episode key: ``object/task/fault/run/planner`` (fault ``-`` for assembly). The seed of an
episode is derived from the config seed and the key's cell part ``object/task/fault/run``
through :class:`numpy.random.SeedSequence` over a SHA-256 of the text, so it does not depend
on the executor, the worker, or the order episodes run in. Planners of the same cell share
the seed (common random numbers), which sharpens the paired comparisons of the report.

The axes (:mod:`causalplan.experiments.axes`): planners that use the causal model play once per
causal model of the axis, and swept α / β values are planner variants (their labels say the
value); none of them enters the seed, so every axis value plays the same seeds. With several
causal models per object and task the key names the model: ``object/task/fault/run/MODEL/label``.

Evolving planners (option ``evolve``): the episodes of one object, task, planner variant and
causal model form a *chain* (``EpisodeSpec.chain``) played in the order ``chain_index``: the
(run, fault) pairs shuffled once per object and task from the config seed, the same order for
every chain (so evolving and fixed planners line up by episode index), because a fixed fault
cycle would teach an evolving model the cycle. Every episode records that index.
"""

from __future__ import annotations

import hashlib
from collections.abc import Container, Iterator
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any

import numpy as np

from causalplan.objects import Task

if TYPE_CHECKING:
    from causalplan.experiments.config import Experiment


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
    causal_model: str  # the causal model's id (crowd#37, expert, ...)
    seed: int
    hcm: Any = field(default=None, hash=False, compare=False)  # the CausalModel itself (None: resolve by id)
    axes: dict[str, Any] = field(default_factory=dict, hash=False, compare=False)  # stored in the ``axes`` column
    chain: str | None = None  # evolving planners: the chain the episode belongs to
    chain_index: int = 0  # the episode's position in its chain (and in the episode order of its object and task)
    #: the run's LLM meter, budget and rate limits (:class:`~causalplan.experiments.budget.LLMContext`), set by the
    #: runner for the process that plays the episode; not part of what the episode is
    llm_context: Any = field(default=None, hash=False, compare=False, repr=False)

    def with_model(self, model: Any) -> EpisodeSpec:
        """The same episode with another causal model object (an evolved one: same id)."""
        return replace(self, hcm=model)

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


def episode_order(
    config_seed: int, obj: str, task: str, faults: list[str | None], runs: int
) -> dict[tuple[str | None, int], int]:
    """(fault, run) -> the episode's index in the chain order of ``obj`` and ``task`` (see the module docstring)."""
    pairs = [(f, r) for r in range(runs) for f in faults]
    if len(faults) == 1:
        return {p: i for i, p in enumerate(pairs)}  # assembly: the runs in order
    perm = np.random.default_rng(episode_seed(config_seed, f"{obj}/{task}/order")).permutation(len(pairs))
    return {pairs[int(j)]: i for i, j in enumerate(perm)}


def expand(experiment: Experiment) -> list[EpisodeSpec]:
    """Every episode of the grid, in order object → task → fault → run → planner → causal model."""
    return list(iter_specs(experiment))


def iter_specs(experiment: Experiment) -> Iterator[EpisodeSpec]:
    """The episodes of :func:`expand`, one at a time (a writer of many stored episodes need not hold them all)."""
    for _, spec in _walk(experiment, frozenset()):
        assert spec is not None
        yield spec


def pending(experiment: Experiment, finished: Container[str]) -> tuple[int, list[EpisodeSpec]]:
    """The grid's size and its episodes whose keys are not in ``finished``, in :func:`expand`'s order. The specs of
    finished episodes are never built (their seeds are most of the cost): a resumed run of a large grid skips them
    in a fraction of the time :func:`expand` takes."""
    total = 0
    todo: list[EpisodeSpec] = []
    for _, spec in _walk(experiment, finished):
        total += 1
        if spec is not None:
            todo.append(spec)
    return total, todo


def _walk(experiment: Experiment, skip: Container[str]) -> Iterator[tuple[str, EpisodeSpec | None]]:
    """Every episode key of the grid in :func:`expand`'s order, with its spec (None for a key in ``skip``)."""
    cfg = experiment.config
    multi = experiment.multi_model
    for obj in experiment.objects:
        for task in cfg.tasks:
            faults: list[str | None] = (
                list(experiment.faults[obj.name]) if Task(task) is Task.TROUBLESHOOTING else [None]
            )
            models = experiment.models_for(obj.name, str(task))
            digests = {id(model): model.digest() for model in models}
            order: dict[tuple[str | None, int], int] | None = None  # made when a spec needs it (a resumed grid: rarely)
            for fault in faults:
                for run in range(cfg.runs):
                    cell = f"{obj.name}/{task}/{fault or '-'}/{run}"
                    seed: int | None = None
                    index = -1
                    for p in experiment.planners:
                        for model in models if p.uses_hcm else models[:1]:
                            segment = f"{model.name}/" if multi and p.uses_hcm else ""
                            key = f"{cell}/{segment}{p.label}"
                            if key in skip:
                                yield key, None
                                continue
                            if seed is None:
                                seed = episode_seed(cfg.seed, cell)
                                if len(faults) == 1:  # one fault location (assembly): the runs in order
                                    index = run
                                else:
                                    if order is None:
                                        order = episode_order(cfg.seed, obj.name, str(task), faults, cfg.runs)
                                    index = order[(fault, run)]
                            axes = {
                                "planner": p.base_label or p.label,
                                "causal_model": model.name,
                                "causal_model_digest": digests[id(model)],
                                "alpha": p.options.get("alpha"),
                                "beta": p.options.get("beta"),
                                "evolve": p.evolve,
                                "episode_index": index,
                            }
                            yield key, EpisodeSpec(
                                key=key,
                                object_ref=obj.ref,
                                object=obj.name,
                                task=str(task),
                                fault=fault,
                                run_index=run,
                                planner=p.name,
                                planner_label=p.label,
                                options=p.options,
                                concurrency=p.concurrency,
                                causal_model=model.name,
                                seed=seed,
                                hcm=model,
                                axes=axes,
                                chain=f"{obj.name}/{task}/{model.name}/{p.label}" if p.evolve else None,
                                chain_index=index,
                            )
