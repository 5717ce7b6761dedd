"""POMCP (docs/design.md#pomcp): exact values on a tiny object, determinism, particle consistency, quality."""

from __future__ import annotations

import itertools
import textwrap
from pathlib import Path

import numpy as np
import pytest

from causalplan.errors import ConfigError
from causalplan.objects import load_object, load_object_file
from causalplan.planners import expected_task_reward, make_planner, run_episode
from causalplan.planners.pomcp import POMCPPlanner, _kernel, pomcp_hcm_planner, pomcp_planner, prior_probabilities
from causalplan.pomdp import Environment, make_problems
from causalplan.pomdp.problem import Problem

TINY = textwrap.dedent(
    """
    name: tiny
    function: Do one thing
    parts:
      A: {function: first}
      B: {function: second}
      C: {function: third}
    assembly:
      connections: [[A, B], [B, C]]
      causal_model: [[A, B]]
    troubleshooting:
      problem: It does not work
      faults: [A, [B, C]]
      causal_model: [A, [A, C]]
    """
)


@pytest.fixture(scope="module")
def tiny(tmp_path_factory: pytest.TempPathFactory):
    path: Path = tmp_path_factory.mktemp("objects") / "tiny.yaml"
    path.write_text(TINY, encoding="utf-8")
    return load_object_file(path)


# ----- exact values by enumeration -----------------------------------------------------
def exact_q(prior: np.ndarray, obs_terminal: bool) -> np.ndarray:
    """Q*(b0, a) of the search's own model (their step reward, no discount), by enumeration.

    The hidden states are every present-vector with its prior weight; the belief after a
    history is the states consistent with it that have not terminated.
    """
    n = len(prior)
    states = [np.array(bits, dtype=bool) for bits in itertools.product([0, 1], repeat=n)]
    weights = [float(np.prod(np.where(s, prior, 1 - prior))) for s in states]

    def q(belief: list[tuple[np.ndarray, float]], visited: frozenset[int], a: int) -> float:
        w_total = sum(w for _, w in belief)
        value = 0.0
        groups: dict[int, list[tuple[np.ndarray, float]]] = {0: [], 1: []}
        for s, w in belief:
            left = sum(1 for i in range(n) if s[i] and i not in visited and i != a)
            terminal = left == 0
            value += w * (-1 + (n if terminal else 0))
            o = int(terminal) if obs_terminal else int(s[a])
            if not terminal:
                groups[o].append((s, w))
        for g in groups.values():
            if g:
                value += sum(w for _, w in g) * v(g, visited | {a})
        return value / w_total

    def v(belief: list[tuple[np.ndarray, float]], visited: frozenset[int]) -> float:
        return max(q(belief, visited, a) for a in range(n) if a not in visited)

    root = list(zip(states, weights, strict=True))
    return np.array([q(root, frozenset(), a) for a in range(n)])


def root_values(prior: np.ndarray, obs_mode: int, sims: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    a = len(prior)
    particles = _kernel.sample_prior(prior, 50_000, seed)
    nodes = sims + 2
    n_count = np.zeros(nodes, dtype=np.int64)
    q_count = np.zeros(nodes * a, dtype=np.int32)
    q_total = np.zeros(nodes * a)
    child = np.full(nodes * a * 2, -1, dtype=np.int32)
    _kernel.search(
        particles,
        len(particles),
        np.zeros(a, dtype=np.uint8),
        sims,
        1.0,
        1000,
        1,
        obs_mode,
        seed + 1,
        n_count,
        q_count,
        q_total,
        child,
        np.zeros(sims, dtype=np.int64),
        np.zeros((sims, a), dtype=np.uint8),
    )
    return q_total[:a] / q_count[:a], q_count[:a]


@pytest.mark.parametrize(
    ("task", "prior_kind", "obs_mode"),
    [
        ("assembly", "hcm", _kernel.OBS_PRESENT),
        ("troubleshooting", "hcm", _kernel.OBS_TERMINAL),
        ("troubleshooting", "hcm", _kernel.OBS_PRESENT),
        ("troubleshooting", "none", _kernel.OBS_PRESENT),
    ],
)
def test_root_values_converge_to_exact_values(tiny, task, prior_kind, obs_mode):
    """Tolerance: the best root action within 0.15, every action well visited within 0.35.

    With 200k simulations the root mean of the best action is within a few hundredths of
    Q*; actions UCB1 neglects keep a downward exploration bias, hence the looser bound.
    """
    problem = make_problems(tiny, task)[0]
    prior = prior_probabilities(problem, prior_kind, 0.8)
    exact = exact_q(prior, obs_terminal=obs_mode == _kernel.OBS_TERMINAL)
    values, counts = root_values(prior, obs_mode, 200_000, seed=11)
    tied = np.flatnonzero(exact >= exact.max() - 1e-9)
    best = int(tied[np.argmax(counts[tied])])  # among equally good actions, the one UCB1 settled on
    assert abs(values[best] - exact[best]) < 0.15, (values, exact)
    well = counts > 2_000
    assert np.all(np.abs(values[well] - exact[well]) < 0.35), (values, exact, counts)
    assert values[best] >= values.max() - 0.15


# ----- reproducibility -------------------------------------------------------------------
def actions(result):
    return [(s.action, s.observation, s.info.value) for s in result.steps]


def test_same_seed_same_trajectory():
    problem = make_problems(load_object("desk_lamp"), "troubleshooting")[2]
    planner = pomcp_planner(simulations=512)
    first = run_episode(problem, planner, seed=5)
    second = run_episode(problem, planner, seed=5)
    assert actions(first) == actions(second)
    others = {tuple(actions(run_episode(problem, planner, seed=s))) for s in range(6, 12)}
    assert len(others | {tuple(actions(first))}) > 1


# ----- particle replenishment ------------------------------------------------------------
def play_and_check(problem: Problem, planner: POMCPPlanner, seed: int, check_failures: bool) -> int:
    """Play an episode step by step; after each update every root particle must agree with the
    observations so far (successes always; failures too if ``check_failures``). Returns the
    number of transforms added over the episode."""
    rng = np.random.default_rng(seed)
    policy = planner.start(problem, rng)
    env = Environment(problem)
    successes: list[int] = []
    failures: list[int] = []
    added = 0
    steps: list = []
    while not env.done:
        decision = policy.decide(steps)
        outcome = env.step(decision.action)
        policy.observe(decision, outcome)
        if outcome.done:
            break
        attr = decision.action.attribute
        assert attr is not None
        a = problem.attribute_index[attr]
        (successes if outcome.observation else failures).append(a)
        parts = policy.particles[: policy.n_particles]
        assert policy.n_particles > 0
        assert np.all(parts[:, successes] == 1)
        if check_failures:
            assert np.all(parts[:, failures] == 0)
        added += policy.last_transforms
    return added


@pytest.mark.parametrize("seed", [1, 2])
def test_corrected_particles_agree_with_every_observation(seed):
    problem = make_problems(load_object("desk_lamp"), "assembly")[0]
    added = play_and_check(problem, pomcp_hcm_planner(simulations=1024, mode="corrected"), seed, True)
    assert added > 0


@pytest.mark.parametrize("seed", [1, 2])
def test_faithful_particles_agree_with_successful_observations(seed):
    problem = make_problems(load_object("desk_lamp"), "assembly")[0]
    # faithful mode (docs/design.md#pomcp-modes): transforms are checked against successes only
    added = play_and_check(problem, pomcp_planner(simulations=1024), seed, False)
    assert added > 0


def test_check_all_keeps_particles_consistent_with_failures_too():
    problem = make_problems(load_object("wall_lamp"), "assembly")[0]
    play_and_check(problem, pomcp_planner(simulations=1024, check="all"), 3, True)


def test_faithful_troubleshooting_transforms_fill_the_belief():
    """After a first step that does not end the episode, the faithful update keeps the tree's
    particles for the observed branch and adds exactly simulations / 16 transforms."""
    obj = load_object("desk_lamp")
    problem = make_problems(obj, "troubleshooting", faults=["Cord"])[0]
    planner = pomcp_planner(simulations=1024)
    policy = planner.start(problem, np.random.default_rng(0))
    env = Environment(problem)
    d = policy.decide([])
    # with seed 0 the search picks Replace(Shade); the Shade is no fault location of the desk lamp
    assert str(d.action) == "Replace(Shade)" and d.action.attribute not in obj.faults
    out = env.step(d.action)
    assert not out.done and not out.observation
    policy.observe(d, out)
    assert planner.n_transforms == 64
    assert policy.last_transforms == 64
    assert 0 < policy.last_from_tree < 1024
    assert policy.n_particles == policy.last_from_tree + 64


# ----- quality -----------------------------------------------------------------------------
def test_pomcp_hcm_close_to_greedy_ceiling_on_wall_lamp():
    """Fixed seeds, 3 faults x 100 runs at 2,048 simulations (SE of the mean ≈ 0.07).

    The mean of their reward must lie within 0.7 of the closed-form greedy ceiling (8 of 9)
    and not above it by more than 0.25 (greedy on a correct prior is Bayes-optimal for one
    fault, so POMCP cannot beat it on average). Faithful POMCP sits a little below the
    ceiling — ~7.6 here, 7.76 in Basu et al. at 16,384 — because in its particle model a
    particle may hold several faults and the search only observes whether the episode ended.
    """
    obj = load_object("wall_lamp")
    ceiling = expected_task_reward(obj, "troubleshooting", "hcm").basu_reward
    planner = pomcp_hcm_planner(simulations=2048)
    rewards = [
        run_episode(p, planner, seed=100 * i + s).basu_reward
        for i, p in enumerate(make_problems(obj, "troubleshooting"))
        for s in range(100)
    ]
    mean = float(np.mean(rewards))
    assert ceiling == pytest.approx(8.0)
    assert ceiling - 0.7 <= mean <= ceiling + 0.25


# ----- configuration -----------------------------------------------------------------------
def test_registry_and_settings():
    planner = make_planner("pomcp+hcm", simulations=256, mode="corrected")
    assert isinstance(planner, POMCPPlanner)
    assert planner.name == "pomcp+hcm"
    s = planner.settings()
    assert s["prior"] == "hcm" and s["simulations"] == 256 and s["transforms"] == 16
    assert s["exploration"] == 1.0 and s["mode"] == "corrected" and s["alpha"] == 0.9
    assert make_planner("pomcp").settings()["prior"] == "none"
    with pytest.raises(ConfigError):
        make_planner("pomcp", mode="sloppy")


def test_info_is_small_and_json_ready():
    import json

    problem = make_problems(load_object("wall_lamp"), "troubleshooting")[0]
    result = run_episode(problem, pomcp_hcm_planner(simulations=256), seed=0)
    for step in result.steps:
        assert step.info.type == "pomcp"
        json.dumps(step.info.model_dump(mode="json"))
    assert result.terminal


def test_prior_probabilities_follow_the_hcm():
    problem = make_problems(load_object("wall_lamp"), "troubleshooting")[0]
    p = prior_probabilities(problem, "hcm", 0.9)
    hcm = problem.hcm_attributes()
    for attr, prob in zip(problem.attributes, p, strict=True):
        assert prob == pytest.approx(0.9 if attr in hcm else 0.1)
    assert np.all(prior_probabilities(problem, "none", 0.9) == 0.5)


def test_out_of_particles_finishes_with_random_untried_actions():
    """As their experiment loop: with no particle left the episode ends with uniform untried actions."""
    problem = make_problems(load_object("desk_lamp"), "assembly")[0]
    result = run_episode(problem, pomcp_planner(simulations=2, transforms=0), seed=4)
    assert result.terminal
    assert all(s.kind == "new" for s in result.steps)
    assert any(s.info.random for s in result.steps[1:])
