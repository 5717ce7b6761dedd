"""The Gymnasium environments: API conformance, rules and rewards as the POMDPs', and planners acting in them."""

from __future__ import annotations

import json
import re
import subprocess
import sys
import warnings
from collections import Counter
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pytest

gymnasium = pytest.importorskip("gymnasium", reason="the Gymnasium envs need the gym extra (pip install 'causalplan[gym]')")

from gymnasium.utils.env_checker import check_env  # noqa: E402

import causalplan.gym as cgym  # noqa: E402
from causalplan import list_objects, load_object, make_planner, run_episode  # noqa: E402
from causalplan.errors import ConfigError, FaultError  # noqa: E402
from causalplan.objects import Task  # noqa: E402
from causalplan.planners.base import Decision  # noqa: E402
from causalplan.planners.greedy import GreedyPlanner  # noqa: E402
from causalplan.planners.record import Step  # noqa: E402
from causalplan.pomdp.actions import InvalidAction  # noqa: E402
from causalplan.pomdp.problem import Problem, StepOutcome  # noqa: E402

IDS = {Task.ASSEMBLY: "causalplan/Assembly-v0", Task.TROUBLESHOOTING: "causalplan/Troubleshooting-v0"}
OBJECTS = list_objects()
CASES = [(obj, task) for obj in OBJECTS for task in Task]


def make(task: Task, **kwargs):
    return gymnasium.make(IDS[task], **kwargs)


def test_the_seven_objects_are_there():
    assert len(OBJECTS) == 7


@pytest.mark.parametrize(("obj", "task"), CASES)
def test_check_env_passes_without_warnings(obj, task):
    env = make(task, object=obj, render_mode="ansi")
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # any complaint of the checker fails the test
        check_env(env.unwrapped)
    env.close()


@pytest.mark.parametrize(("obj", "task"), CASES)
def test_spaces_follow_the_problem(obj, task):
    env = make(task, object=obj)
    inner = env.unwrapped
    problem = inner.problem if inner._env else inner._template
    a = problem.n_actions
    assert env.action_space == gymnasium.spaces.Discrete(a)
    assert env.observation_space["tried"] == gymnasium.spaces.MultiBinary(a)
    assert env.observation_space["last"] == gymnasium.spaces.Discrete(3)
    assert inner.attribute_labels == tuple(x.label for x in load_object(obj).attributes(task))
    obs, info = env.reset(seed=0)
    assert obs["last"] == cgym.LAST_NONE
    assert obs["tried"].dtype == np.int8 and not obs["tried"].any()
    assert info["action_mask"].dtype == np.int8 and info["action_mask"].all()
    assert info["steps"] == 0


@pytest.mark.parametrize(("obj", "task"), CASES)
@pytest.mark.parametrize("planner", ["greedy", "random", "oracle"])
def test_a_planner_through_the_env_plays_as_run_episode(obj, task, planner):
    env = make(task, object=obj)
    for seed in (0, 7):
        got = cgym.play(env, make_planner(planner), seed=seed)
        want = run_episode(env.unwrapped.problem, make_planner(planner), seed=seed)
        assert got.fault == want.fault
        assert [s.action for s in got.steps] == [s.action for s in want.steps]
        assert [(s.kind, s.observation, s.reward, s.basu_reward) for s in got.steps] == [
            (s.kind, s.observation, s.reward, s.basu_reward) for s in want.steps
        ]
        assert (got.reward, got.basu_reward, got.terminal) == (want.reward, want.basu_reward, want.terminal)
        assert got.steps == want.steps  # decision logs included
        timing = {"elapsed_s", "planner_s"}
        assert got.model_dump(exclude=timing) == want.model_dump(exclude=timing)


@pytest.mark.parametrize("reward", ["paper", "basu"])
def test_the_env_returns_the_chosen_reward_of_the_same_trajectory(reward):
    env = make(Task.TROUBLESHOOTING, object="desk_lamp", reward=reward)
    env.reset(seed=11)
    agent = cgym.PlannerAgent(make_planner("random"), env)
    agent.start(3)
    total, done = 0.0, False
    while not done:
        obs, r, terminated, truncated, info = env.step(agent.act())
        agent.observe(obs, r, terminated, truncated, info)
        total += float(r)
        done = terminated or truncated
    steps = agent.steps
    assert total == sum(s.reward if reward == "paper" else s.basu_reward for s in steps)
    want = run_episode(env.unwrapped.problem, make_planner("random"), seed=3)
    assert [s.action for s in steps] == [s.action for s in want.steps]


class _InvalidFirst:
    """Greedy, except that its first answer names no action (as an LLM's unparseable answer)."""

    name = "invalid-first"

    def __init__(self):
        self.greedy = GreedyPlanner()

    def start(self, problem: Problem, rng: np.random.Generator):
        inner = self.greedy.start(problem, rng)

        class Policy:
            def decide(self, history: Sequence[Step]) -> Decision:
                return Decision(InvalidAction("unparseable", "???")) if not history else inner.decide(history)

            def observe(self, decision: Decision, outcome: StepOutcome) -> None:
                inner.observe(decision, outcome)

        return Policy()

    def settings(self):
        return {}


def test_an_invalid_answer_is_a_wasted_step_in_the_env_too():
    env = make(Task.TROUBLESHOOTING, object="wall_lamp", fault="Cord")
    got = cgym.play(env, _InvalidFirst(), seed=2)
    want = run_episode(env.unwrapped.problem, _InvalidFirst(), seed=2)
    assert got.steps[0].kind == "invalid" and got.steps[0].attribute is None
    assert [s.action for s in got.steps] == [s.action for s in want.steps]
    assert (got.reward, got.basu_reward) == (want.reward, want.basu_reward)


def test_reset_draws_the_fault_uniformly_from_the_seed():
    env = make(Task.TROUBLESHOOTING, object="wall_lamp")
    faults = [f.label for f in load_object("wall_lamp").faults]
    drawn = []
    for seed in range(300):
        env.reset(seed=seed)
        drawn.append(env.unwrapped.problem.fault.label)
    counts = Counter(drawn)
    assert set(counts) == set(faults)
    assert all(70 <= c <= 130 for c in counts.values()), counts  # 100 expected each; ±30 is > 5 SD
    env.reset(seed=42)
    first = env.unwrapped.problem.fault
    env.reset(seed=42)
    assert env.unwrapped.problem.fault == first
    # without a seed, reset goes on drawing from the same generator
    assert len({(env.reset(), env.unwrapped.problem.fault)[1] for _ in range(40)}) > 1


def test_a_fixed_fault_and_the_fault_option():
    env = make(Task.TROUBLESHOOTING, object="sink", fault="Taps")
    for seed in range(5):
        env.reset(seed=seed)
        assert env.unwrapped.problem.fault.label == "Taps"
    env.reset(seed=0, options={"fault": "Faucet"})
    assert env.unwrapped.problem.fault.label == "Faucet"


def test_the_action_mask_is_honoured_by_masked_sampling():
    env = make(Task.ASSEMBLY, object="toilet")
    env.action_space.seed(5)
    obs, info = env.reset(seed=5)
    a = env.action_space.n
    kinds, done, terminated = [], False, False
    while not done:
        mask = info["action_mask"]
        assert np.array_equal(mask, 1 - obs["tried"])
        action = env.action_space.sample(mask=mask)
        assert mask[action] == 1
        obs, _, terminated, truncated, info = env.step(action)
        assert info["action_mask"][action] == 0 and obs["tried"][action] == 1
        kinds.append(info["kind"])
        done = terminated or truncated
    # never a repeat; every attribute tried at most once, so every true connection is found within A steps
    assert set(kinds) == {"new"} and len(kinds) <= a and terminated


def test_random_agent_smoke_on_every_object_and_task():
    for obj, task in CASES:
        env = make(task, object=obj, reward="basu")
        obs, info = env.reset(seed=1)
        env.action_space.seed(1)
        a, total, n, done = env.action_space.n, 0.0, 0, False
        while not done:
            obs, r, terminated, truncated, info = env.step(env.action_space.sample())
            assert env.observation_space.contains(obs)
            total += float(r)
            n += 1
            done = terminated or truncated
        assert n <= a and info["steps"] == n
        assert terminated != truncated
        assert truncated == (n == a and not terminated)
        problem = env.unwrapped.problem
        assert total <= problem.basu_max_reward


def test_a_repeat_is_a_wasted_step_in_both_rewards():
    env = make(Task.TROUBLESHOOTING, object="wall_lamp", fault="Lightbulb")
    env.reset(seed=0)
    cord = env.unwrapped.attribute_labels.index("Cord")
    obs, r, terminated, truncated, info = env.step(cord)
    assert (obs["last"], r, info["kind"], info["basu_reward"]) == (cgym.LAST_FAILURE, -1.0, "new", -1)
    obs, r, terminated, truncated, info = env.step(cord)
    assert (obs["last"], r, info["kind"], info["basu_reward"]) == (cgym.LAST_FAILURE, -1.0, "repeat", -10)
    assert not (terminated or truncated)


def test_solving_gives_the_terminal_reward_in_either_unit():
    for reward, want in (("paper", 10.0), ("basu", 9.0)):  # wall lamp: P + n = 10; Basu: -1 + A = 9
        env = make(Task.TROUBLESHOOTING, object="wall_lamp", fault="Lightbulb", reward=reward)
        env.reset(seed=0)
        obs, r, terminated, truncated, _ = env.step(env.unwrapped.attribute_labels.index("Lightbulb"))
        assert (r, terminated, truncated, obs["last"]) == (want, True, False, cgym.LAST_SUCCESS)


def test_truncated_at_the_step_limit():
    env = make(Task.TROUBLESHOOTING, object="flashlight", fault="Lightbulb")
    env.reset(seed=0)
    a = env.action_space.n
    lens = env.unwrapped.attribute_labels.index("Lens")
    for k in range(1, a + 1):
        _, r, terminated, truncated, _ = env.step(lens)
        assert r == -1.0 and not terminated
        assert truncated == (k == a)
    with pytest.raises(gymnasium.error.ResetNeeded):
        env.unwrapped.step(lens)


def test_render_ansi_shows_the_state():
    env = make(Task.TROUBLESHOOTING, object="wall_lamp", fault="Cord", render_mode="ansi")
    env.reset(seed=0)
    env.step(env.unwrapped.attribute_labels.index("Lightbulb"))
    text = env.render()
    assert "wall lamp" in text and "No light is being produced" in text
    assert "step 1/10 (running)" in text
    assert "last: Replace(Lightbulb) -> failure" in text
    assert "tried (1/10): Lightbulb -" in text
    assert cgym.AssemblyEnv().render() is None  # no render_mode, nothing rendered


def test_object_file_and_causal_model_arguments(tmp_path: Path):
    obj = load_object("wall_lamp")
    src = Path(obj.source)
    copy = tmp_path / "my_lamp.yaml"
    copy.write_text(src.read_text())
    env = make(Task.ASSEMBLY, object=str(copy))
    env.reset(seed=0)
    assert env.unwrapped.problem.object.source == str(copy)
    model = obj.causal_model(Task.ASSEMBLY)
    empty = type(model).from_attributes("empty", Task.ASSEMBLY, [])
    env = make(Task.ASSEMBLY, object="wall_lamp", causal_model=empty)
    env.reset(seed=0)
    assert env.unwrapped.problem.causal_model is empty
    models = tmp_path / "models.txt"
    models.write_text("backplate,lampbody|cord,lightbulb\nlampbody,lightbulb\n")
    env = make(Task.ASSEMBLY, object="wall_lamp", causal_model=f"{models}:1")
    env.reset(seed=0)
    assert env.unwrapped.problem.hcm_attributes() == {obj.attribute("Backplate", "Lamp_body"), obj.attribute("Cord", "Lightbulb")}
    env = make(Task.TROUBLESHOOTING, object="wall_lamp", causal_model="none")
    env.reset(seed=0)
    assert not env.unwrapped.problem.hcm_attributes()


def test_bad_arguments_and_calls_are_clear_errors():
    with pytest.raises(ConfigError, match="reward"):
        make(Task.ASSEMBLY, reward="dollars")
    with pytest.raises(ConfigError, match="fault"):
        cgym.CausalplanEnv(Task.ASSEMBLY, "wall_lamp", fault="Cord")
    with pytest.raises(FaultError, match="Backplate"):
        make(Task.TROUBLESHOOTING, object="wall_lamp", fault="Backplate")
    with pytest.raises(ConfigError, match="render_mode"):
        cgym.TroubleshootingEnv(render_mode="human")
    env = cgym.TroubleshootingEnv()
    with pytest.raises(gymnasium.error.ResetNeeded):
        env.step(0)
    with pytest.raises(ConfigError, match=r"fault 3 is not the label of a fault location; use one of Lightbulb"):
        env.reset(seed=0, options={"fault": 3})  # an AttributeError before
    with pytest.raises(ConfigError, match=r"reset option 'faults' is unknown; the options are fault"):
        env.reset(seed=0, options={"faults": "Cord"})  # silently ignored before
    with pytest.raises(ConfigError, match="not the label"):
        cgym.CausalplanEnv(Task.TROUBLESHOOTING, "wall_lamp", fault=["Cord"])  # type: ignore[arg-type]
    env.reset(seed=0)
    with pytest.raises(gymnasium.error.InvalidAction):
        env.step(env.action_space.n)


def test_an_unknown_keyword_to_make_is_the_projects_one_line_error_not_a_type_error():
    with pytest.raises(ConfigError, match=r"^causalplan/Assembly-v0: unknown keyword 'fault'; use one of object, "
                                          r"reward, causal_model, render_mode; assembly has no fault"):
        gymnasium.make("causalplan/Assembly-v0", fault="Cord")  # a TypeError before
    with pytest.raises(ConfigError, match=r"^causalplan/Troubleshooting-v0: unknown keyword 'faults'; use one of "
                                          r"object, fault, reward"):
        gymnasium.make("causalplan/Troubleshooting-v0", faults="Cord")


def test_gymnasium_is_imported_only_by_causalplan_gym_and_a_missing_one_names_the_extra():
    code = "import sys, causalplan, causalplan.planners; print('gymnasium' in sys.modules)"
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert proc.stdout.strip() == "False", proc.stderr
    code = "import sys; sys.modules['gymnasium'] = None; import causalplan.gym"
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert proc.returncode != 0
    assert "pip install 'causalplan[gym]'" in proc.stderr


def test_the_docs_gymnasium_example_runs(capsys):
    section = (Path(__file__).resolve().parents[2] / "docs" / "how-to" / "gymnasium.md").read_text()
    (code,) = re.findall(r"<<'EOF'\n(.*?)\nEOF\n", section, flags=re.S)
    exec(compile(code, "docs/how-to/gymnasium.md", "exec"), {})
    out = capsys.readouterr().out.splitlines()
    assert "step 1/78 (running)" in out
    fault, n_steps, reward, basu = out[-1].split()
    assert fault in {f.label for f in load_object("bicycle").faults}
    assert int(reward) == 78 - (int(n_steps) - 1)  # (P + n) - (s - 1), solved within the limit
    assert int(basu) == 78 - int(n_steps)  # A - s: greedy never repeats


ANSWERS = [
    "no idea",  # unparseable: an invalid action, a wasted step
    '{"reasoning": "r", "next_step": {"action": "Replace", "parts": ["Socket"]}}',  # a hallucinated part
    '{"reasoning": "r", "next_step": {"action": "Replace", "parts": ["Backplate"]}}',
    '{"reasoning": "r", "next_step": {"action": "Replace", "parts": ["Cord"]}}',
] + ["x"] * 8


@pytest.mark.parametrize("planner", ["llm", "llm+hcm"])
def test_llm_planners_through_the_env_play_as_run_episode(planner, tmp_path, monkeypatch):
    monkeypatch.setenv("CAUSALPLAN_CACHE_DIR", str(tmp_path / "cache"))
    answers = tmp_path / "answers.json"
    answers.write_text(json.dumps(ANSWERS))
    env = make(Task.TROUBLESHOOTING, object="wall_lamp", fault="Lightbulb")
    got = cgym.play(env, make_planner(planner, llm=f"scripted:{answers}"), seed=4)
    want = run_episode(env.unwrapped.problem, make_planner(planner, llm=f"scripted:{answers}"), seed=4)
    dumps = []
    for record in (got, want):
        dump = record.model_dump(exclude={"elapsed_s", "planner_s", "llm_s"})
        for step in dump["steps"]:
            step["info"]["llm"].pop("latency_s")
        dumps.append(dump)
    assert dumps[0] == dumps[1]
    if planner == "llm":  # the LLM's own invalid answers are wasted steps in the env too
        assert [s.kind for s in got.steps[:2]] == ["invalid", "invalid"] and not got.terminal
    else:  # the hybrid replaces them by greedy choices and solves it
        assert got.terminal and "Replace(Lightbulb)" in got.actions


@pytest.mark.parametrize("planner", ["pomcp", "pomcp+hcm"])
@pytest.mark.parametrize("task", list(Task))
def test_pomcp_through_the_env_plays_as_run_episode(planner, task):
    pytest.importorskip("numba", reason="the POMCP planners need numba (pip install 'causalplan[pomcp]')")
    env = make(task, object="desk_lamp")
    got = cgym.play(env, make_planner(planner, simulations=512), seed=4)
    want = run_episode(env.unwrapped.problem, make_planner(planner, simulations=512), seed=4)
    timing = {"elapsed_s", "planner_s"}
    assert got.model_dump(exclude=timing) == want.model_dump(exclude=timing)
