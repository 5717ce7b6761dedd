"""The closed-form distribution of an episode's length (greedy on a prior, random play): hand-worked cases,
and its mean is the expected length of ``closed_form.expected_steps`` on every catalogue problem."""

from __future__ import annotations

import numpy as np
import pytest

from causalplan.objects import CATALOGUE, load_object
from causalplan.planners.closed_form import expected_steps, steps_distribution
from causalplan.planners.greedy import GreedyPlanner
from causalplan.planners.random_planner import RandomPlanner
from causalplan.planners.run import run_episode
from causalplan.pomdp import make_problems


def _problem(task: str, fault: str | None = None):  # type: ignore[no-untyped-def]
    return make_problems(load_object("wall_lamp"), task, [fault] if fault else None)[0]


def test_hand_worked_wall_lamp() -> None:
    # assembly: 3 true connections among 6 pairs; random play ends at s with probability C(s-1, 2) / C(6, 3)
    assert steps_distribution(_problem("assembly"), "none") == pytest.approx((0, 0, 1 / 20, 3 / 20, 6 / 20, 10 / 20))
    # the expert HCM is exactly the 3 true connections: greedy plays them first, 3 steps
    assert steps_distribution(_problem("assembly"), "hcm") == pytest.approx((0, 0, 1, 0, 0, 0))
    # α < 0.5: the HCM's attributes come last, so the last true one is played at step 6
    assert steps_distribution(_problem("assembly"), "hcm", 0.2) == pytest.approx((0, 0, 0, 0, 0, 1))
    # troubleshooting (10 actions, one fault, which the HCM's 3 attributes hold): uniform over 10, or over 3
    cord = _problem("troubleshooting", "Cord")
    assert steps_distribution(cord, "none") == pytest.approx((0.1,) * 10)
    assert steps_distribution(cord, "hcm") == pytest.approx((1 / 3, 1 / 3, 1 / 3, *(0,) * 7))
    # fixed tie-breaks: the HCM group in attribute order is Lightbulb-Cord, Lightbulb, Cord
    assert steps_distribution(cord, "hcm", tie_break="first") == (0, 0, 1, *(0,) * 7)
    assert steps_distribution(cord, "hcm", tie_break="last") == (1, *(0,) * 9)


@pytest.mark.parametrize("name", sorted(CATALOGUE))
def test_its_mean_is_the_expected_length(name: str) -> None:
    obj = load_object(name)
    for task in ("assembly", "troubleshooting"):
        for problem in make_problems(obj, task):
            for prior, alpha in (("hcm", 0.9), ("none", 0.9), ("hcm", 0.2)):
                d = steps_distribution(problem, prior, alpha)
                assert sum(d) == pytest.approx(1.0)
                assert len(d) == problem.n_actions
                assert sum((s + 1) * p for s, p in enumerate(d)) == pytest.approx(expected_steps(problem, prior, alpha))


def test_it_matches_played_episodes() -> None:
    # 4,000 seeded episodes per planner on the desk lamp's first fault: each frequency within 4 standard errors
    problem = make_problems(load_object("desk_lamp"), "troubleshooting")[0]
    for planner, prior in ((GreedyPlanner(), "hcm"), (RandomPlanner(), "none")):
        d = np.array(steps_distribution(problem, prior))
        counts = np.bincount([run_episode(problem, planner, seed).n_steps for seed in range(4_000)],
                             minlength=problem.n_actions + 1)[1:]
        freq = counts / 4_000
        se = np.sqrt(d * (1 - d) / 4_000)
        assert np.all(np.abs(freq - d) <= 4 * se + 1e-12), (freq, d)
