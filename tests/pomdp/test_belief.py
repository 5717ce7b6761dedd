"""The factored belief: priors, filtering, greedy with seeded tie-breaks, and laws that hold for all inputs."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from causalplan.objects import Task, load_object
from causalplan.pomdp import FactoredBelief
from causalplan.pomdp.belief import TIE_BREAKERS

WALL = load_object("wall_lamp")
ATTRS = WALL.attributes(Task.TROUBLESHOOTING)
HCM = WALL.causal_model(Task.TROUBLESHOOTING).attributes


def test_priors() -> None:
    b = FactoredBelief.from_hcm(ATTRS, HCM, 0.9)
    assert {a.label for a, p in b.items() if p == 0.9} == {"Cord", "Lightbulb", "Lightbulb-Cord"}
    assert all(abs(p - 0.1) < 1e-12 for a, p in b.items() if a not in HCM)
    assert set(FactoredBelief.uninformative(ATTRS).as_dict().values()) == {0.5}


def test_case2_update_persists_as_in_fig8() -> None:
    b = FactoredBelief.from_hcm(ATTRS, HCM, 0.9)
    a = WALL.attribute("Lamp_body", "Lightbulb")
    assert abs(b.average_with(a, 0.7) - 0.4) < 1e-12
    assert abs(b.average_with(a, 0.7) - 0.55) < 1e-12


def test_greedy_ties_are_seeded_not_ordered() -> None:
    b = FactoredBelief.from_hcm(ATTRS, HCM, 0.9)
    picks = {b.greedy(np.random.default_rng(s)).label for s in range(40)}
    assert picks == {"Cord", "Lightbulb", "Lightbulb-Cord"}
    same = [b.greedy(np.random.default_rng(7)) for _ in range(5)]
    assert len(set(same)) == 1


def test_first_and_last_tie_breaks_take_the_ends_in_attribute_order() -> None:
    """The tied attributes of the wall lamp's expert prior, in attribute order (pairs first, then parts):
    Lightbulb-Cord, Lightbulb, Cord. ``first`` takes Lightbulb-Cord, ``last`` Cord, whatever the seed."""
    b = FactoredBelief.from_hcm(ATTRS, HCM, 0.9)
    assert [a.label for a in b.best()] == ["Lightbulb-Cord", "Lightbulb", "Cord"]
    for seed in range(5):
        assert b.greedy(np.random.default_rng(seed), TIE_BREAKERS["first"]).label == "Lightbulb-Cord"
        assert b.greedy(np.random.default_rng(seed), TIE_BREAKERS["last"]).label == "Cord"
    b.filter(WALL.attribute("Cord"))  # two left tied: the ends move with the belief
    assert b.greedy(np.random.default_rng(0), TIE_BREAKERS["last"]).label == "Lightbulb"
    assert b.greedy(np.random.default_rng(0), TIE_BREAKERS["first"]).label == "Lightbulb-Cord"


@settings(max_examples=200, deadline=None)
@given(
    alpha=st.floats(0, 1),
    betas=st.lists(st.tuples(st.integers(0, len(ATTRS) - 1), st.floats(0, 1)), max_size=30),
    drop=st.integers(0, len(ATTRS) - 1),
)
def test_belief_stays_in_unit_interval_and_filter_removes_exactly_one(alpha, betas, drop) -> None:
    b = FactoredBelief.from_hcm(ATTRS, HCM, alpha)
    for i, beta in betas:
        b.average_with(ATTRS[i], beta)
    assert all(0.0 <= p <= 1.0 for _, p in b.items())
    before = {a for a, _ in b.items()}
    b.filter(ATTRS[drop])
    assert before - {a for a, _ in b.items()} == {ATTRS[drop]}
