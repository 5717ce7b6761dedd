"""Hand-worked episodes scored in both reward units (DESIGN §3)."""

from __future__ import annotations

import pytest

from causalplan.objects import load_object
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
            InvalidAction("unknown_part", "Socket"),  # wasted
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
