"""Evolving causal models: the HCM carried into episode k + 1 learns from what episodes 1..k observed.

The rule (planner option ``evolve``, for ``greedy``, ``llm+hcm`` and ``pomcp+hcm``): every
attribute has a Beta belief that it is present (a true connection, or the fault). Its prior
comes from the starting causal model and α as ``w`` pseudo-counts (``evolve_weight``, default 2):

    Beta(w·α, w·(1 − α))   for an attribute the starting HCM marks
    Beta(w·(1 − α), w·α)   for every other attribute

so its mean is the usual α / 1 − α prior. An episode's executed steps are the evidence: a step
that acted on an attribute for the first time and *succeeded* (a true connection made, the
fault found) adds one to its first count; one that *failed* adds one to its second. Repeats,
invalid actions and attributes never tried add nothing. Episode k + 1 starts from the
posterior means

    B_0(att) = (w·prior(att) + successes(att)) / (w + successes(att) + failures(att))

and its HCM — the set the hybrid's case 3 trusts — is the attributes whose mean is ≥ 1/2 (at
the start exactly the starting model's, for α > 1/2). Evidence is kept as counts per attribute
label in an :class:`EvolvedModel` (a :class:`~causalplan.objects.causal_model.CausalModel`
whose ``attributes`` stay the starting model's, so its name and digest do too); planners
with ``evolve`` off ignore the counts.

In an experiment grid the runs of an evolving cell — same object, task, planner, causal model,
α and β — form one chain, played in order (run-major, then fault order: for troubleshooting the
model learns across fault locations): :mod:`causalplan.experiments.chains`. In Python,
:func:`play_chain` plays a list of problems in order with one planner.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from causalplan.objects.attribute import Attribute
from causalplan.objects.causal_model import CausalModel
from causalplan.pomdp.reward import StepKind

#: B_0 of an attribute at or above which the evolved HCM marks it.
HCM_THRESHOLD = 0.5

Evidence = tuple[tuple[str, int, int], ...]  # (attribute label, successes, failures), sorted by label


@dataclass(frozen=True)
class EvolvedModel(CausalModel):
    """A starting causal model and the evidence of the episodes played so far (see the module docstring)."""

    evidence: Evidence = ()
    episodes: int = 0  # how many episodes the evidence comes from

    def counts(self) -> dict[str, tuple[int, int]]:
        return {label: (s, f) for label, s, f in self.evidence}


def _step_fields(step: Any) -> tuple[str | None, str, bool]:
    if isinstance(step, Mapping):
        return step.get("attribute"), str(step.get("kind")), bool(step.get("observation"))
    return step.attribute, str(step.kind), bool(step.observation)


@dataclass
class EvidenceCounts:
    """Successes and failures per attribute label, accumulated over episodes."""

    successes: dict[str, int] = field(default_factory=dict)
    failures: dict[str, int] = field(default_factory=dict)
    episodes: int = 0

    def add_episode(self, steps: Iterable[Any]) -> None:
        """Count one episode's steps (:class:`~causalplan.planners.record.Step` or their stored mappings)."""
        for step in steps:
            label, kind, observation = _step_fields(step)
            if label is None or kind != StepKind.NEW:
                continue
            target = self.successes if observation else self.failures
            target[label] = target.get(label, 0) + 1
        self.episodes += 1

    def evidence(self) -> Evidence:
        labels = sorted(set(self.successes) | set(self.failures))
        return tuple((a, self.successes.get(a, 0), self.failures.get(a, 0)) for a in labels)

    def model(self, start: CausalModel) -> EvolvedModel:
        """``start`` carrying this evidence (name, task, attributes and source are the starting model's)."""
        base = start
        if isinstance(start, EvolvedModel):
            base = CausalModel(start.name, start.task, start.attributes, start.source)
        return EvolvedModel(base.name, base.task, base.attributes, base.source, evidence=self.evidence(), episodes=self.episodes)


def posterior_means(
    attributes: Sequence[Attribute], hcm: Iterable[Attribute], alpha: float, weight: float, evidence: Evidence = ()
) -> dict[Attribute, float]:
    """B_0(att) = (w·prior(att) + s) / (w + s + f), prior(att) = α on the HCM, 1 − α elsewhere."""
    marked = frozenset(hcm)
    counts = {label: (s, f) for label, s, f in evidence}
    out = {}
    for a in attributes:
        s, f = counts.get(a.label, (0, 0))
        p0 = alpha if a in marked else 1.0 - alpha
        out[a] = (weight * p0 + s) / (weight + s + f)
    return out


def evolved_prior(problem: Any, alpha: float, weight: float) -> dict[Attribute, float] | None:
    """The evolved B_0 of ``problem`` (None when its causal model carries no evidence: use the plain prior)."""
    model = problem.causal_model
    if not isinstance(model, EvolvedModel):
        return None
    return posterior_means(problem.attributes, problem.hcm_attributes(), alpha, weight, model.evidence)


def evolved_hcm(problem: Any, alpha: float, weight: float) -> frozenset[Attribute]:
    """The evolved HCM: the attributes whose B_0 is at least :data:`HCM_THRESHOLD` (the plain HCM without evidence)."""
    means = evolved_prior(problem, alpha, weight)
    if means is None:
        return frozenset(problem.hcm_attributes())
    return frozenset(a for a, p in means.items() if p >= HCM_THRESHOLD)


def play_chain(
    problems: Sequence[Any], planner: Any, seeds: Sequence[int], *, start: CausalModel | None = None
) -> list[Any]:
    """Play ``problems`` in order with one ``planner``, each episode starting from the evidence of
    the earlier ones (from ``start``, default the first problem's causal model); returns the records.
    With ``evolve`` off the planner ignores the evidence (the episodes are then independent)."""
    from causalplan.planners.run import run_episode

    if len(seeds) != len(problems):
        raise ValueError("one seed per problem")
    base = start if start is not None else problems[0].causal_model
    counts = EvidenceCounts()
    records = []
    for problem, seed in zip(problems, seeds, strict=True):
        record = run_episode(replace(problem, causal_model=counts.model(base)), planner, int(seed))
        counts.add_episode(record.steps)
        records.append(record)
    return records


def chain_rewards(records: Sequence[Any]) -> np.ndarray:
    """Reward % of each episode of a chain, in order (for plots and tests)."""
    return np.array([r.reward_pct for r in records], dtype=float)
