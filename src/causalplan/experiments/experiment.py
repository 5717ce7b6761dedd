"""A validated experiment: the config, its objects loaded, its planners resolved, and what the hash covers."""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

from causalplan.experiments.config_schema import ExperimentConfig
from causalplan.experiments.option_files import option_file_digests
from causalplan.llm.elicit import elicited_model
from causalplan.objects import CausalModel, load_object
from causalplan.objects.sources import resolve_causal_models
from causalplan.redact import redact_json


@dataclass(frozen=True)
class ResolvedPlanner:
    """A planner with the config-wide settings merged into its options."""

    name: str
    label: str
    options: dict[str, Any]
    concurrency: str  # process | thread
    base_label: str = ""  # the config's label (``label`` adds the swept values)
    axes: dict[str, Any] = field(default_factory=dict, hash=False)  # swept α / β values of this variant
    uses_hcm: bool = False
    evolve: bool = False
    #: the options whose file paths were resolved, as hashed: a declared input file by its name (its
    #: content is hashed apart, under "files"), ``cache_path`` as the config wrote it
    hashed: dict[str, Any] = field(default_factory=dict, hash=False)
    #: the options set that are declared operational (retries, budgets, the cache): not in the config hash
    operational: frozenset[str] = frozenset()


@dataclass(frozen=True)
class ResolvedObject:
    ref: str  # catalogue name or absolute file path, as load_object takes it
    name: str
    digest: str  # sha256 of the object file


def _hash(canonical: dict[str, Any]) -> str:
    text = json.dumps(canonical, sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


@dataclass
class Experiment:
    """A validated config, with its objects loaded and its planners resolved."""

    config: ExperimentConfig
    source: str
    objects: list[ResolvedObject]
    planners: list[ResolvedPlanner]
    faults: dict[str, list[str]]  # object name -> fault labels run for troubleshooting
    #: (object, task) -> the causal models of the axis (an ``llm:SPEC`` entry is its spec until elicited)
    causal_models: dict[tuple[str, str], list[Any]] = field(default_factory=dict)
    sweeps: dict[str, list[Any]] = field(default_factory=dict)  # alpha / beta -> the axis values
    comparisons: list[tuple[str, str]] | None = None  # the config's pairs, expanded over swept variants
    data_dir: str | None = None

    @property
    def name(self) -> str:
        return self.config.name

    @property
    def legacy_causal_model(self) -> bool:
        """One spec naming the object's own model (``expert`` or an attached name): hashed as before the axis."""
        raw = self.config.causal_model
        if not isinstance(raw, str):
            return False
        return all(len(v) == 1 and isinstance(v[0], CausalModel) and v[0].name == raw.strip()
                   for v in self.causal_models.values())

    @property
    def multi_model(self) -> bool:
        """Whether an object and task has several causal models (then episode keys name the model)."""
        return any(len(v) > 1 for v in self.causal_models.values())

    def models_for(self, obj: str, task: str) -> list[CausalModel]:
        """The causal models of the axis for ``obj`` and ``task``; an ``llm:SPEC`` is elicited here, once."""
        models = self.causal_models.get((obj, str(task)))
        if models is None:
            return []
        if any(isinstance(m, str) for m in models):
            ref = next(o.ref for o in self.objects if o.name == obj)
            loaded = load_object(ref)
            models[:] = [m if isinstance(m, CausalModel) else
                         resolve_causal_models(loaded, task, m, data_dir=self.data_dir, seed=self.config.seed,
                                               elicit=elicited_model)[0]
                         for m in models]
        return list(models)

    def canonical(self, *, operational: bool = False) -> dict[str, Any]:
        """What determines the episodes: the hash covers exactly this. ``operational``: with the options
        declared operational (retries, budgets, the cache) too, as the store keeps the config, and as
        hashes were taken before they were left out (:attr:`legacy_config_hash`)."""
        c = self.config

        def options(p: ResolvedPlanner) -> dict[str, Any]:
            values = {**p.options, **p.hashed}
            return redact_json(values if operational else {k: v for k, v in values.items() if k not in p.operational})

        return {
            "objects": [{"name": o.name, "sha256": o.digest} for o in self.objects],
            "tasks": [str(t) for t in c.tasks],
            "planners": [
                {"name": p.name, "label": p.label, "options": options(p),  # no credentials
                 **({"files": files} if (files := self.option_files.get(p.label)) else {})}
                for p in self.planners
            ],
            "runs": c.runs,
            "seed": c.seed,
            "faults": self.faults,
            "causal_model": c.causal_model,
            **({} if self.legacy_causal_model else {"causal_models": {
                # an llm:SPEC model by its spec: it is elicited when the grid expands, after the hash is taken
                f"{o}/{t}": [f"{m.name}@{m.digest()}" if isinstance(m, CausalModel) and not m.name.startswith("llm:")
                             else (m.name if isinstance(m, CausalModel) else m) for m in models]
                for (o, t), models in self.causal_models.items()
            }}),
            **({"on_bad_model": c.on_bad_model} if c.on_bad_model != "error" else {}),
        }

    @cached_property
    def option_files(self) -> dict[str, dict[str, str]]:
        """Planner label -> {option: digest of the file the option names}, for planners with any."""
        return {p.label: files for p in self.planners if (files := option_file_digests(p.options))}

    @cached_property
    def config_hash(self) -> str:
        return _hash(self.canonical())

    @cached_property
    def legacy_config_hash(self) -> str:
        """The hash as taken before operational options were left out: a store written then still resumes."""
        return _hash(self.canonical(operational=True))

    def to_json(self) -> dict[str, Any]:
        """The config as stored with the experiment (reports read labels and comparisons from it)."""
        return {
            "name": self.name,
            "description": self.config.description,
            "source": self.source,
            "config_hash": self.config_hash,
            **self.canonical(operational=True),
            "comparisons": [list(p) for p in self.comparisons] if self.comparisons else None,
            "alpha": self.sweeps["alpha"] if len(self.sweeps.get("alpha", ())) > 1 else self.config.alpha,
            "beta": self.sweeps["beta"] if len(self.sweeps.get("beta", ())) > 1 else self.config.beta,
            "simulations": self.config.simulations,
        }
