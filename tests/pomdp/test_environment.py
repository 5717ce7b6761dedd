"""Hand-worked episodes scored in both reward units (docs/design.md#rewards)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from causalplan.objects import load_object
from causalplan.planners import Decision, run_episode
from causalplan.pomdp import (
    CONNECT,
    INSPECT,
    REPLACE,
    Action,
    Environment,
    InvalidAction,
    assembly_problem,
    troubleshooting_problem,
)


def play(problem, actions):
    env = Environment(problem)
    return [env.step(a) for a in actions], env


def test_wall_lamp_troubleshooting_in_two_steps_scores_90_percent() -> None:
    p = troubleshooting_problem(load_object("wall_lamp"), "Lightbulb")
    assert (p.n_pairs, p.n_parts, p.n_actions, p.step_limit, p.terminal_bonus) == (6, 4, 10, 10, 10)
    outcomes, env = play(p, [Action(REPLACE, ("Cord",)), Action(REPLACE, ("Lightbulb",))])
    assert [o.observation for o in outcomes] == [False, True]
    assert [o.reward for o in outcomes] == [-1, 10]
    assert sum(o.reward for o in outcomes) == 9 and p.max_reward == 10  # 9 / 10 = 90 %
    assert [o.basu_reward for o in outcomes] == [-1, 9]
    assert sum(o.basu_reward for o in outcomes) == 8 and p.basu_max_reward == 9
    assert env.terminal and outcomes[-1].done


def test_assembly_episode_with_repeat_and_invalid_in_both_units() -> None:
    obj = load_object("wall_lamp")
    p = assembly_problem(obj)
    assert (p.n_actions, p.step_limit, p.terminal_bonus, p.max_reward, p.basu_max_reward) == (6, 6, 10, 8, 3)
    c = lambda a, b: Action(CONNECT, obj.attribute(a, b).parts)  # noqa: E731
    outcomes, env = play(
        p,
        [
            c("Backplate", "Lamp_body"),  # success
            c("Backplate", "Cord"),  # failure
            c("Cord", "Backplate"),  # repeat: wasted
            c("Lamp_body", "Lightbulb"),  # success
            InvalidAction("hallucinated-part", "Socket"),  # wasted
            c("Cord", "Lightbulb"),  # last true connection: terminal
        ],
    )
    assert [o.kind for o in outcomes] == ["new", "new", "repeat", "new", "invalid", "new"]
    assert [o.observation for o in outcomes] == [True, False, False, True, False, True]
    # paper: five steps at -1, the terminal one +(P + n) = +10
    assert [o.reward for o in outcomes] == [-1, -1, -1, -1, -1, 10]
    assert sum(o.reward for o in outcomes) == 5  # 5 / 8 = 62.5 %
    # Basu et al.: -1, -1, -10 (repeat), -1, -1, -1 + A (A = 6)
    assert [o.basu_reward for o in outcomes] == [-1, -1, -10, -1, -1, 5]
    assert sum(o.basu_reward for o in outcomes) == -9
    assert env.terminal


def test_running_out_of_steps_scores_minus_s() -> None:
    p = troubleshooting_problem(load_object("wall_lamp"), "Cord")
    outcomes, env = play(p, [InvalidAction("unparseable")] * p.step_limit)
    assert sum(o.reward for o in outcomes) == -10 and outcomes[-1].truncated and not env.terminal
    with pytest.raises(RuntimeError):
        env.step(Action(REPLACE, ("Cord",)))


def test_wrong_verb_for_the_attribute_is_invalid() -> None:
    p = troubleshooting_problem(load_object("wall_lamp"), "Cord")
    outcomes, _ = play(p, [Action(INSPECT, ("Cord",)), Action(CONNECT, ("Lightbulb", "Cord"))])
    assert [o.kind for o in outcomes] == ["invalid", "invalid"]


def test_fault_must_be_a_fault_location() -> None:
    from causalplan.errors import FaultError

    with pytest.raises(FaultError, match="'Backplate' is not a fault location; choose one of"):
        troubleshooting_problem(load_object("wall_lamp"), "Backplate")
    p = troubleshooting_problem(load_object("wall_lamp"), "cord,lightbulb")
    assert p.fault is not None and p.fault.label == "Lightbulb-Cord"


# ----- the production path: run_episode's record, in both units ---------------------------
@dataclass
class Script:
    """A planner that plays a fixed list of actions (then repeats the last one)."""

    actions: list
    name: str = "script"

    def start(self, problem, rng: np.random.Generator) -> Script:
        self.i = 0
        return self

    def decide(self, history) -> Decision:
        self.i += 1
        return Decision(self.actions[min(self.i, len(self.actions)) - 1])

    def observe(self, decision, outcome) -> None:
        pass

    def settings(self) -> dict:
        return {}


LAMP = load_object("wall_lamp")


def R(part: str) -> Action:
    return Action(REPLACE, (part,))


def Ins(a: str, b: str) -> Action:
    return Action(INSPECT, LAMP.attribute(a, b).parts)


def C(a: str, b: str) -> Action:
    return Action(CONNECT, LAMP.attribute(a, b).parts)


BAD = InvalidAction("hallucinated-part", "Socket")


@pytest.mark.parametrize(
    ("task", "fault", "actions", "steps", "terminal", "reward", "basu"),
    [
        # wall lamp: P = 6, n = 4, P + n = 10; troubleshooting A = 10, assembly A = 6 (k = 3)
        # fail, repeat, invalid, success: paper -1 -1 -1 +10; Basu -1 -10 -1 (-1 + 10)
        ("troubleshooting", "Cord", [R("Lightbulb"), R("Lightbulb"), BAD, R("Cord")], 4, True, 7, -3),
        ("troubleshooting", "Lightbulb-Cord", [Ins("Cord", "Lightbulb")], 1, True, 10, 9),
        # ten failures: paper -10; Basu -1 (first) + 9 repeats at -10
        ("troubleshooting", "Cord", [R("Backplate")], 10, False, -10, -91),
        ("troubleshooting", "Cord", [BAD], 10, False, -10, -10),
        # the oracle's three connections: paper -1 -1 +10 = 8 (the max); Basu -1 -1 (-1 + 6) = 3 (the max)
        ("assembly", None, [C("Backplate", "Lamp_body"), C("Lamp_body", "Lightbulb"), C("Cord", "Lightbulb")], 3, True, 8, 3),
        # a repeat and an invalid answer between successes: paper 10 - 4; Basu -1 -10 -1 -1 (-1 + 6)
        ("assembly", None, [C("Backplate", "Lamp_body"), C("Lamp_body", "Backplate"), BAD, C("Lamp_body", "Lightbulb"),
                            C("Cord", "Lightbulb")], 5, True, 6, -8),
        ("assembly", None, [C("Cord", "Backplate")], 6, False, -6, -51),
    ],
)
def test_run_episode_scores_hand_worked_totals_in_both_units(task, fault, actions, steps, terminal, reward, basu) -> None:
    problem = troubleshooting_problem(LAMP, fault) if fault else assembly_problem(LAMP)
    record = run_episode(problem, Script(actions), seed=0)
    assert (record.n_steps, record.terminal, record.reward, record.basu_reward) == (steps, terminal, reward, basu)
    assert record.reward_pct == pytest.approx(100 * reward / problem.max_reward)
    assert record.basu_reward_pct == pytest.approx(100 * basu / problem.basu_max_reward)


PROBLEMS = [assembly_problem(LAMP)] + [troubleshooting_problem(LAMP, f.label) for f in LAMP.faults]


@settings(max_examples=150, deadline=None)
@given(st.sampled_from(PROBLEMS), st.data())
def test_run_episode_totals_follow_design_section_3(problem, data) -> None:
    """For any played sequence (new, repeated and invalid actions): paper reward (P + n) - (s - 1)
    if solved in s steps, else -s; Basu et al. -s, -9 more per repeat, +A if solved. Hence both
    units give the same step count."""
    choices = st.sampled_from(problem.actions) | st.just(BAD) | st.sampled_from(problem.actions[:2])
    actions = data.draw(st.lists(choices, min_size=1, max_size=problem.step_limit))
    record = run_episode(problem, Script(actions), seed=0)
    s, solved = record.n_steps, record.terminal
    repeats = sum(step.kind == "repeat" for step in record.steps)
    assert s <= problem.step_limit and (solved or s == problem.step_limit)
    assert record.reward == (problem.terminal_bonus - (s - 1) if solved else -s)
    assert record.basu_reward == -s - 9 * repeats + (problem.n_actions if solved else 0)
    # the step count read back from each unit
    assert (problem.terminal_bonus + 1 - record.reward if solved else -record.reward) == s
    assert -(record.basu_reward - (problem.n_actions if solved else 0) + 9 * repeats) == s
    # the stored row keeps the same totals
    row = record.to_row()
    assert (row["steps"], row["reward"], row["basu_reward"]) == (s, record.reward, record.basu_reward)
