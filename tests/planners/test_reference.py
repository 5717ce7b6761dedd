"""Greedy, random and oracle: exact hand-checked averages, closed forms, determinism."""

from __future__ import annotations

import numpy as np
import pytest

from causalplan.objects import CATALOGUE, Task, load_object
from causalplan.planners import expected_task_reward, make_planner, run_episode
from causalplan.planners.closed_form import expected_reward
from causalplan.pomdp import assembly_problem, make_problems


def mean_pct(obj_name: str, task: Task, planner: str, seed: int, **opts) -> float:
    planner_ = make_planner(planner, **opts)
    results = [run_episode(p, planner_, seed) for p in make_problems(load_object(obj_name), task)]
    return sum(r.reward for r in results) / sum(r.max_reward for r in results)


@pytest.mark.parametrize("seed", [0, 1, 2, 17])
def test_greedy_hcm_over_all_wall_lamp_faults_is_exactly_90_percent(seed: int) -> None:
    # Same seed for every fault: the tie-break order is the same permutation of the three
    # HCM attributes, so the faults are found at steps 1, 2, 3 in some order: 9/10 on average.
    assert mean_pct("wall_lamp", Task.TROUBLESHOOTING, "greedy", seed) == pytest.approx(0.9, abs=1e-12)


@pytest.mark.parametrize("seed", [0, 5])
def test_greedy_hcm_over_all_bicycle_faults_is_71_of_78(seed: int) -> None:
    assert mean_pct("bicycle", Task.TROUBLESHOOTING, "greedy", seed) == pytest.approx(71 / 78, abs=1e-12)
    assert expected_task_reward(load_object("bicycle"), Task.TROUBLESHOOTING).reward_pct == pytest.approx(
        100 * 71 / 78
    )


def test_closed_form_matches_the_design_references() -> None:
    desk = load_object("desk_lamp")
    assert expected_task_reward(desk, Task.TROUBLESHOOTING).basu_reward == 17  # greedy 17 of 20
    assert expected_task_reward(desk, Task.TROUBLESHOOTING, prior="none").basu_reward == 10  # random 10
    assert expected_task_reward(load_object("wall_lamp"), Task.TROUBLESHOOTING).reward_pct == pytest.approx(90.0)


@pytest.mark.parametrize(("obj", "task", "prior"), [
    ("desk_lamp", Task.ASSEMBLY, "hcm"),
    ("toilet", Task.ASSEMBLY, "hcm"),
    ("kerosene_lamp", Task.TROUBLESHOOTING, "none"),
])
def test_simulated_greedy_matches_closed_form(obj: str, task: Task, prior: str) -> None:
    # 400 seeds per problem; the standard error of the mean step count is < 0.5 steps for
    # these objects, so 4 standard errors is < 2 steps: a fixed-seed check that cannot flake.
    o = load_object(obj)
    planner = make_planner("greedy", prior=prior)
    for p in make_problems(o, task):
        steps = np.array([run_episode(p, planner, s).n_steps for s in range(400)])
        exact = expected_reward(p, prior).steps
        assert abs(steps.mean() - exact) < 4 * steps.std(ddof=1) / np.sqrt(len(steps)) + 1e-9


def test_random_planner_matches_closed_form_and_never_repeats() -> None:
    p = make_problems(load_object("flashlight"), Task.TROUBLESHOOTING)[0]
    planner = make_planner("random")
    results = [run_episode(p, planner, s) for s in range(600)]
    assert all(len(set(r.actions)) == r.n_steps for r in results)
    steps = np.array([r.n_steps for r in results])
    assert abs(steps.mean() - expected_reward(p, "none").steps) < 4 * steps.std(ddof=1) / np.sqrt(len(steps))


@pytest.mark.parametrize("name", CATALOGUE)
def test_oracle_scores_the_maximum(name: str) -> None:
    for p in make_problems(load_object(name), Task.ASSEMBLY) + make_problems(load_object(name), Task.TROUBLESHOOTING):
        r = run_episode(p, make_planner("oracle"), 0)
        assert r.reward == r.max_reward and r.basu_reward == r.basu_max_reward and r.reward_pct == 100.0


def test_same_seed_same_trajectory_different_seeds_differ() -> None:
    p = assembly_problem(load_object("bicycle"))
    for name in ("greedy", "random"):
        planner = make_planner(name)
        a = run_episode(p, planner, 42).actions
        assert a == run_episode(p, planner, 42).actions
        assert any(run_episode(p, planner, s).actions != a for s in range(43, 48))


def test_uninformative_greedy_is_not_the_hcm_greedy() -> None:
    p = assembly_problem(load_object("bicycle"))
    hcm = [run_episode(p, make_planner("greedy"), s).n_steps for s in range(50)]
    none = [run_episode(p, make_planner("greedy", prior="none"), s).n_steps for s in range(50)]
    assert np.mean(none) > np.mean(hcm)


def test_unknown_option_is_a_config_error() -> None:
    from causalplan.errors import ConfigError

    with pytest.raises(ConfigError, match=r"^planner random: unknown option alpha=0\.9; its options: none$"):
        make_planner("random", alpha=0.9)
    message = r"^planner greedy: option tie_break='alphabetical': must be one of 'random', 'first', 'last'$"
    with pytest.raises(ConfigError, match=message):
        make_planner("greedy", tie_break="alphabetical")
