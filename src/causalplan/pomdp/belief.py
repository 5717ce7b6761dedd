"""The factored belief of paper §3.3 and its greedy policy.

B(h, HCM) = ∏_{att ∈ F} P(att ∈ TS | h, HCM), one independent probability per attribute.

- Uninformative prior: P = 0.5 for every attribute.
- HCM prior: P = α if att is in the HCM, 1 - α otherwise.
- Filtering: an attribute that was acted on leaves the belief, whatever the outcome.
- Greedy policy: Greedy_π(B) acts on the attribute of highest belief; ties are broken by
  a seeded RNG (or a fixed rule, to reproduce a published log), never by set order.
"""

from __future__ import annotations

from collections.abc import Callable, Collection, Iterable, Sequence
from typing import Literal, get_args

import numpy as np

from causalplan.objects.attribute import Attribute

#: Beliefs closer than this count as tied.
TIE_TOLERANCE = 1e-12

#: α, the prior belief in an attribute the HCM marks (paper §4.2: 0.9).
DEFAULT_ALPHA = 0.9

#: The priors: ``hcm`` (α on the HCM's attributes, 1 − α elsewhere) or ``none`` (0.5 everywhere) —
#: the one declaration of their names (the planners' ``prior`` option takes this type).
Prior = Literal["hcm", "none"]
PRIORS: tuple[str, ...] = get_args(Prior)


def prior(attributes: Iterable[Attribute], hcm: Collection[Attribute], kind: str, alpha: float) -> dict[Attribute, float]:
    """B_0(att), the one prior of every planner (factored belief and POMCP's particles alike):
    α if att ∈ HCM else 1 − α (``kind="hcm"``), or 0.5 (``kind="none"``)."""
    if kind == "none":
        return {a: 0.5 for a in attributes}
    if kind != "hcm":
        raise ValueError(f"unknown prior {kind!r}; use one of {', '.join(PRIORS)}")
    return {a: (alpha if a in hcm else 1.0 - alpha) for a in attributes}

TieBreaker = Callable[[Sequence[Attribute], np.random.Generator], Attribute]


def tie_break_random(candidates: Sequence[Attribute], rng: np.random.Generator) -> Attribute:
    """Uniform among the tied attributes (in attribute order), from the seeded ``rng``."""
    return candidates[int(rng.integers(len(candidates)))] if len(candidates) > 1 else candidates[0]


def tie_break_first(candidates: Sequence[Attribute], rng: np.random.Generator) -> Attribute:
    return candidates[0]


def tie_break_last(candidates: Sequence[Attribute], rng: np.random.Generator) -> Attribute:
    """The last tied attribute in attribute order: the choices of the paper's Fig. 8 log."""
    return candidates[-1]


#: The tie-break rules by name — the one declaration of the names (the planners' ``tie_break`` option
#: takes this type): ``random`` (seeded), ``first`` / ``last`` in attribute order.
TieBreak = Literal["random", "first", "last"]
TIE_BREAKERS: dict[str, TieBreaker] = dict(
    zip(get_args(TieBreak), (tie_break_random, tie_break_first, tie_break_last), strict=True)
)


class FactoredBelief:
    """P(att ∈ TS) for the attributes not yet acted on, in a fixed attribute order."""

    def __init__(self, probabilities: dict[Attribute, float]):
        self._p: dict[Attribute, float] = dict(probabilities)

    # ----- priors -----------------------------------------------------------------
    @classmethod
    def uninformative(cls, attributes: Iterable[Attribute]) -> FactoredBelief:
        """P(att ∈ TS) = 0.5 for every attribute."""
        return cls(prior(attributes, (), "none", DEFAULT_ALPHA))

    @classmethod
    def from_hcm(cls, attributes: Iterable[Attribute], hcm: Iterable[Attribute], alpha: float) -> FactoredBelief:
        """P(att ∈ TS | HCM) = α if att ∈ HCM else 1 - α."""
        return cls(prior(attributes, frozenset(hcm), "hcm", alpha))

    # ----- queries ----------------------------------------------------------------
    def __contains__(self, attribute: object) -> bool:
        return attribute in self._p

    def __getitem__(self, attribute: Attribute) -> float:
        return self._p[attribute]

    def __len__(self) -> int:
        return len(self._p)

    def items(self) -> list[tuple[Attribute, float]]:
        return list(self._p.items())

    def as_dict(self) -> dict[str, float]:
        """Labels → probabilities, for logs (the form of Fig. 8)."""
        return {a.label: p for a, p in self._p.items()}

    def copy(self) -> FactoredBelief:
        return FactoredBelief(self._p)

    # ----- updates ----------------------------------------------------------------
    def filter(self, attribute: Attribute | None) -> None:
        """Remove an acted-on attribute (a no-op for one already removed or None)."""
        if attribute is not None:
            self._p.pop(attribute, None)

    def set(self, attribute: Attribute, probability: float) -> None:
        if attribute not in self._p:
            raise KeyError(attribute)
        self._p[attribute] = float(probability)

    def average_with(self, attribute: Attribute, beta: float) -> float:
        """B(att) ← (B(att) + β) / 2, the hybrid's case-2 update (§3.3.2); returns the new value."""
        new = (self._p[attribute] + beta) / 2
        self._p[attribute] = new
        return new

    # ----- policy -----------------------------------------------------------------
    def best(self) -> list[Attribute]:
        """The attributes of highest belief, in attribute order."""
        if not self._p:
            return []
        top = max(self._p.values())
        return [a for a, p in self._p.items() if p >= top - TIE_TOLERANCE]

    def greedy(self, rng: np.random.Generator, tie_break: TieBreaker = tie_break_random) -> Attribute:
        """Greedy_π(B): the attribute of highest belief, ties broken by ``tie_break``."""
        candidates = self.best()
        if not candidates:
            raise ValueError("the belief is empty: every attribute was acted on")
        return tie_break(candidates, rng)
