"""The assistant's sessions: a planner against a person's answers (no hidden truth), stored step by step."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from causalplan.assist import AssistError, AssistSession, AssistStore, SessionChanged, create_session, parse_key, plain_action
from causalplan.assist.session import assist_problem
from causalplan.errors import ConfigError
from causalplan.objects import Task, load_object
from causalplan.pomdp.actions import CONNECT, INSPECT, REPLACE, Action
from causalplan.pomdp.reward import StepKind

WALL = load_object("wall_lamp")
BONUS = WALL.n_pairs + WALL.n_parts  # P + n = 6 + 4


@pytest.fixture
def store(tmp_path: Path) -> AssistStore:
    return AssistStore(tmp_path / "assist.sqlite")


def _play(session: AssistSession, keys: str) -> list[str]:
    """Answer each key to the suggestion shown; return the actions answered."""
    actions = []
    for key in keys:
        decision = session.suggest()
        if key != "u":
            assert decision is not None
            actions.append(str(decision.action))
        session.answer(key)
    return actions


def test_the_problem_has_no_hidden_truth() -> None:
    problem = assist_problem(WALL, Task.TROUBLESHOOTING, WALL.causal_model(Task.TROUBLESHOOTING))
    assert problem.truth == frozenset() and problem.fault is None
    assert problem.n_actions == BONUS


def test_troubleshooting_rewards_are_the_papers(store: AssistStore) -> None:
    session = create_session(store, "wall_lamp", "troubleshooting", "greedy", seed=1)
    actions = _play(session, "nny")
    assert session.status == "solved"
    record = session.record()
    assert record.kind == "assist" and record.n_steps == 3
    assert [s.reward for s in record.steps] == [-1, -1, BONUS]
    assert record.reward == BONUS - 2 and record.max_reward == BONUS
    assert record.fault == record.steps[-1].attribute  # the fault found is the attribute that worked
    assert actions[0] in {"Replace(Lightbulb)", "Replace(Cord)", "Inspect_and_correct_if_necessary(Lightbulb, Cord)"}
    assert session.suggest() is None
    with pytest.raises(AssistError, match="over"):
        session.answer("n")


def test_every_step_is_stored_as_it_happens(store: AssistStore) -> None:
    session = create_session(store, "wall_lamp", "troubleshooting", "greedy", seed=1)
    _play(session, "n")
    row = store.session(session.id)
    assert row.steps == 1 and row.reward == -1 and row.status == "ongoing"
    assert [s.answer for s in store.steps(session.id)] == ["n"]
    session.suggest()
    assert store.session(session.id).pending is not None  # the suggestion shown is stored too


def test_skip_removes_the_attribute_without_a_reward(store: AssistStore) -> None:
    session = create_session(store, "wall_lamp", "troubleshooting", "greedy", seed=3)
    first = session.suggest()
    assert first is not None and first.action.attribute is not None
    skipped = first.action.attribute
    session.answer("s")
    assert session.belief is not None and skipped not in session.belief
    assert session.reward == 0 and session.n_answered == 0
    step = session.steps[-1].step
    assert step.kind == StepKind.SKIP and step.reward == 0 and step.basu_reward == 0
    rest = _play(session, "n" * 8)[:-1]
    assert str(first.action) not in rest


def test_undo_replays_into_a_fresh_policy(store: AssistStore) -> None:
    session = create_session(store, "wall_lamp", "troubleshooting", "greedy", seed=2)
    _play(session, "n")
    second = session.suggest()
    assert second is not None and session.belief is not None
    belief_before = session.belief.as_dict()
    _play(session, "n")
    assert session.reward == -2
    session.answer("u")
    assert session.reward == -1 and len(store.steps(session.id)) == 1
    again = session.suggest()
    assert again is not None and str(again.action) == str(second.action)  # the undone step is suggested again
    assert session.belief is not None and session.belief.as_dict() == belief_before
    session.answer("u")
    assert session.steps == []
    with pytest.raises(AssistError, match="nothing to undo"):
        session.answer("u")


def test_undo_of_a_solved_session_reopens_it(store: AssistStore) -> None:
    session = create_session(store, "wall_lamp", "troubleshooting", "greedy", seed=1)
    _play(session, "y")
    assert session.status == "solved"
    session.answer("u")
    assert session.status == "ongoing" and store.session(session.id).status == "ongoing"


def test_resume_rebuilds_the_same_state(store: AssistStore) -> None:
    session = create_session(store, "desk_lamp", "troubleshooting", "greedy", seed=5)
    _play(session, "nsn")
    shown = session.suggest()
    assert shown is not None and session.belief is not None
    again = AssistSession(AssistStore(store.url), session.id)  # another process, the same store
    assert again.pending is not None and str(again.pending.action) == str(shown.action)
    assert again.belief is not None and again.belief.as_dict() == session.belief.as_dict()
    assert again.reward == session.reward == -2 and again.skipped == session.skipped
    _play(again, "y")
    assert again.status == "solved"


def test_a_write_from_elsewhere_is_detected(store: AssistStore) -> None:
    here = create_session(store, "wall_lamp", "troubleshooting", "greedy", seed=1)
    here.suggest()
    there = AssistSession(store, here.id)
    _play(there, "n")
    with pytest.raises(SessionChanged):
        here.answer("n")  # computed on the old revision: refused, and the session reloaded
    assert here.n_answered == 1 and here.revision == store.session(here.id).revision
    here.answer("n")
    assert [s.answer for s in store.steps(here.id)] == ["n", "n"]


def test_assembly_ends_when_every_connection_is_found(store: AssistStore) -> None:
    session = create_session(store, "wall_lamp", "assembly", "greedy", seed=0)
    while session.status == "ongoing":
        decision = session.suggest()
        assert decision is not None and decision.action.verb == CONNECT
        session.answer("y" if decision.action.attribute in WALL.connections else "n")
    record = session.record()
    assert session.status == "solved" and record.terminal
    k = len(WALL.connections)
    assert sum(s.observation for s in record.steps) == k
    assert record.max_reward == WALL.n_pairs + WALL.n_parts - (k - 1)
    assert record.reward == record.max_reward - (record.n_steps - k)


def test_assembly_done_ends_the_session(store: AssistStore) -> None:
    session = create_session(store, "wall_lamp", "assembly", "greedy", seed=0)
    _play(session, "nd")
    record = session.record()
    assert session.status == "solved" and record.n_steps == 2 and record.reward == -1 + BONUS
    assert record.max_reward == BONUS  # one connection confirmed: k = 1


def test_running_out_of_actions_ends_unsolved(store: AssistStore) -> None:
    session = create_session(store, "wall_lamp", "troubleshooting", "random", seed=0)
    _play(session, "n" * (BONUS - 1) + "s")
    assert session.status == "unsolved" and session.suggest() is None
    assert session.reward == -(BONUS - 1)


def test_oracle_is_refused(store: AssistStore) -> None:
    with pytest.raises(ConfigError, match="ground truth"):
        create_session(store, "wall_lamp", "troubleshooting", "oracle")


def test_unknown_session(store: AssistStore) -> None:
    with pytest.raises(AssistError, match="no session 42"):
        AssistSession(store, 42)


def test_keys_and_plain_words() -> None:
    assert [parse_key(x) for x in ("y", " Yes ", "N", "skip", "[u]", "why", "q", "", "x", None)] == [
        "y", "y", "n", "s", "u", "w", "q", None, None, None]
    assert plain_action(Action(REPLACE, ("Lightbulb",))) == "Replace the Lightbulb."
    assert plain_action(Action(CONNECT, ("Cord", "Plug"))) == "Connect the Cord and the Plug."
    assert plain_action(Action(INSPECT, ("Lamp_body", "Cord"))).startswith("Inspect the Lamp body and the Cord")


def _scripted(tmp_path: Path, answers: list[dict[str, Any]]) -> str:
    path = tmp_path / "answers.json"
    path.write_text(json.dumps([json.dumps(a) for a in answers]), encoding="utf-8")
    return f"scripted:{path}"


def _answer(action: str, parts: list[str], why: str) -> dict[str, Any]:
    return {"reasoning": why, "next_step": {"action": action, "parts": parts}}


class CountingBackend:
    def __init__(self, inner: Any):
        self.inner = inner
        self.calls = 0

    def generate(self, request: Any) -> Any:
        self.calls += 1
        return self.inner.generate(request)


def test_hybrid_explains_and_undo_asks_no_llm(store: AssistStore, tmp_path: Path) -> None:
    spec = _scripted(tmp_path, [
        _answer("Replace", ["Lightbulb"], "The bulb may be burnt out."),
        _answer("Replace", ["Backplate"], "The backplate could be loose."),
        _answer("Replace", ["Cord"], "Power may not reach it."),
        _answer("Replace", ["Cord"], "Power may not reach it."),
    ])
    session = create_session(store, "wall_lamp", "troubleshooting", "llm+hcm", {"llm": spec}, seed=4)
    counting = CountingBackend(session.planner.backend)  # type: ignore[union-attr]
    session.planner.backend = counting  # type: ignore[union-attr]
    first = session.suggest()
    assert first is not None and str(first.action) == "Replace(Lightbulb)"
    reason = " ".join(session.reason())
    assert "causal model agrees (case 3)" in reason and "The bulb may be burnt out." in reason and "Belief:" in reason
    session.answer("n")
    second = session.suggest()  # Backplate is outside the HCM: case 2, its belief raised, greedy acts
    assert second is not None and "case 2" in " ".join(session.reason())
    assert counting.calls == 2
    session.answer("n")
    session.answer("u")
    assert counting.calls == 2  # the replay used the stored answers
    assert session.pending is not None and str(session.pending.action) == str(second.action)
    resumed = AssistSession(store, session.id)
    assert resumed.pending is not None and str(resumed.pending.action) == str(second.action)
    assert resumed.belief is not None and session.belief is not None
    assert resumed.belief.as_dict() == session.belief.as_dict()


def test_a_wasted_llm_suggestion_is_scored_without_asking(store: AssistStore, tmp_path: Path) -> None:
    spec = _scripted(tmp_path, [
        _answer("Replace", ["Lightbulb"], "bulb"),
        _answer("Replace", ["Lightbulb"], "bulb again"),  # a repeat: a wasted step, as in the simulation
        {"nonsense": True},  # unparseable: wasted too
        _answer("Replace", ["Cord"], "cord"),
    ])
    session = create_session(store, "wall_lamp", "troubleshooting", "llm", {"llm": spec}, seed=0)
    _play(session, "n")
    shown = session.suggest()
    assert shown is not None and str(shown.action) == "Replace(Cord)"
    assert [s.answer for s in session.steps] == ["n", "auto", "auto"]
    assert [s.step.kind for s in session.steps] == [StepKind.NEW, StepKind.REPEAT, StepKind.INVALID]
    assert session.reward == -3 and session.n_answered == 3
    session.answer("u")  # takes back the person's answer and the wasted steps after it
    assert session.steps == [] and session.pending is not None and str(session.pending.action) == "Replace(Lightbulb)"


def test_pomcp_helps_too(store: AssistStore) -> None:
    pytest.importorskip("numba")
    session = create_session(store, "wall_lamp", "troubleshooting", "pomcp+hcm", {"simulations": 64}, seed=0)
    first = session.suggest()
    assert first is not None and "POMCP" in " ".join(session.reason())
    _play(session, "n")
    shown = session.suggest()
    again = AssistSession(store, session.id)  # the search replays from the seed, to the same state
    assert shown is not None and again.pending is not None and str(again.pending.action) == str(shown.action)
    _play(again, "y")
    assert again.status == "solved"


def test_a_session_is_read_as_of_one_moment(store: AssistStore, monkeypatch: pytest.MonkeyPatch) -> None:
    """The row and its steps come from one read transaction: a step another process commits between the
    two reads is not paired with the older row (a browser page gave a false 404 "cannot be replayed")."""
    session = create_session(store, "wall_lamp", Task.TROUBLESHOOTING, "greedy", seed=1)
    _play(session, "n")
    other = AssistSession(AssistStore(store.url), session.id)  # another process's view
    real = AssistStore._steps

    def steps_after_a_write(self, conn, session_id):  # type: ignore[no-untyped-def]
        if not getattr(other, "_wrote", False):
            other._wrote = True  # type: ignore[attr-defined]
            other.answer("n")  # committed between reading the row and reading the steps
        return real(self, conn, session_id)

    monkeypatch.setattr(AssistStore, "_steps", steps_after_a_write)
    row, steps = store.load(session.id)
    assert row.steps == len(steps) == 1  # the snapshot before the other write
    monkeypatch.undo()
    row, steps = store.load(session.id)
    assert row.steps == len(steps) == 2
    assert AssistSession(store, session.id).n_answered == 2
