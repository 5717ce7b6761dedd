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
    assert session.reward == 0 and session.n_answered == 0 and session.step_number == 2
    step = session.steps[-1].step
    assert step.kind == StepKind.SKIP and step.reward == 0 and step.basu_reward == 0


def test_a_skipped_step_is_offered_again_once_nothing_more_likely_is_left(store: AssistStore) -> None:
    """Skip means "not now": the real fault skipped first (before, it was lost for good, and the session
    ended "not solved" after 9 steps) comes back after the other likely causes, and solves it."""
    session = create_session(store, "wall_lamp", "troubleshooting", "greedy", seed=3)
    first = session.suggest()
    assert first is not None and str(first.action) == "Replace(Cord)"  # one of the three the model names (0.9)
    session.answer("s")
    others = _play(session, "nn")  # the two other causes of belief 0.9 (not less likely than the Cord was)
    assert str(first.action) not in others
    again = session.suggest()
    assert again is not None and str(again.action) == str(first.action)  # every cause left is at 0.1 < 0.9
    assert "You skipped this step earlier" in " ".join(session.reason())
    assert session.step_number == 4  # the numbers go on: 1 skipped, 2, 3, now 4
    session.answer("y")
    assert session.status == "solved" and session.record().fault == "Cord"
    assert session.summary() == "Solved in 3 steps (and 1 skip): the fault was the Cord."
    resumed = AssistSession(store, session.id)  # the offer again replays from the stored steps
    assert [str(s.step.action) for s in resumed.steps] == [str(s.step.action) for s in session.steps]
    assert resumed.status == "solved"


def test_a_session_stored_before_skips_were_offered_again_still_replays(store: AssistStore,
                                                                         monkeypatch: pytest.MonkeyPatch) -> None:
    session = create_session(store, "wall_lamp", "troubleshooting", "greedy", seed=3)
    with monkeypatch.context() as m:
        m.setattr(AssistSession, "_due_again", lambda self: None)  # the old rule: a skip was for good
        _play(session, "snnn")
    stored = [s.step.action for s in store.steps(session.id)]
    resumed = AssistSession(store, session.id)  # was "cannot be replayed" with the new rule
    assert [s.step.action for s in resumed.steps] == stored and resumed.deferred == {}


def test_a_step_skipped_twice_stays_skipped_and_the_end_says_so(store: AssistStore) -> None:
    session = create_session(store, "wall_lamp", "troubleshooting", "random", seed=0)
    _play(session, "s")
    assert dict(session.chances())[session.skipped[0]] > 0  # still a likely cause (it showed "0 %")
    _play(session, "n" * (BONUS - 1))  # random has no belief: offered again when nothing else is left
    again = session.suggest()
    assert again is not None and session.status == "ongoing"  # not ended unsolved with the skip untried
    assert again.action.attribute is not None and again.action.attribute.label == session.skipped[0]
    session.answer("s")
    assert session.status == "unsolved" and session.suggest() is None
    assert session.summary() == (f"Not solved: nothing left to suggest after {BONUS - 1} steps (and 2 skips). "
                                 f"Skipped: {plain_action(again.action)}")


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
    _play(session, "n")
    session.suggest()
    left = session.expected_left()
    assert len(left) == 1 and left[0] in {a.label for a in session.hcm.attributes}  # 3 expected, 1 tried, 1 shown
    _play(session, "d")
    record = session.record()
    assert session.status == "solved" and record.n_steps == 2 and record.reward == -1 + BONUS
    assert record.max_reward == BONUS  # one connection confirmed: k = 1
    summary = session.summary()
    assert summary.startswith("Assembled in 2 steps. You said it was complete; the causal model expected more, "
                              "not made: ") and " and " in summary


def test_running_out_of_actions_ends_unsolved(store: AssistStore) -> None:
    session = create_session(store, "wall_lamp", "troubleshooting", "random", seed=0)
    _play(session, "n" * (BONUS - 1) + "ss")  # the last one skipped, offered again at once, skipped again
    assert session.status == "unsolved" and session.suggest() is None
    assert session.reward == -(BONUS - 1)


def test_oracle_is_refused(store: AssistStore) -> None:
    with pytest.raises(ConfigError, match="ground truth"):
        create_session(store, "wall_lamp", "troubleshooting", "oracle")


def test_unknown_session(store: AssistStore) -> None:
    with pytest.raises(AssistError, match="no session 42"):
        AssistSession(store, 42)


def test_likely_causes_are_percentages_of_what_is_left() -> None:
    from causalplan.assist.words import likely_line, percentages

    # a tie is a tie: equal beliefs get equal numbers (34, 33, 33 ranked one of three tied causes first)
    assert percentages([("a", 0.9), ("b", 0.9), ("c", 0.9)]) == [("a", 33), ("b", 33), ("c", 33)]
    assert sum(p for _, p in percentages([(str(i), 0.1 + i / 7) for i in range(7)])) == 100
    # 3 × 0.9 + 7 × 0.1 (the wall lamp's first step): 26.5 % and 2.9 % exactly
    wall = percentages([(str(i), 0.9 if i < 3 else 0.1) for i in range(10)])
    assert [p for _, p in wall] == [26] * 3 + [3] * 7
    line = likely_line("troubleshooting", [("Cord", 0.9), ("Lightbulb", 0.1), ("Cord-Lightbulb", 0.9)])
    assert line is not None and "Cord\u00a047\u00a0%" in line  # never wrapped between a cause and its share
    line = line.replace("\u00a0", " ")
    assert line == "Most likely causes: Cord 47 %, Cord–Lightbulb joint 47 %, Lightbulb 6 %"  # 47.4 / 47.4 / 5.3
    # a larger value never shows a smaller number: 10.6 × 3 and 10.5 with 2 units left give 10 each, not 10, 10, 10, 11
    assert [p for _, p in percentages([("a", 10.6), ("b", 10.6), ("c", 10.6), ("d", 10.5), ("e", 57.7)])][:4] == [10] * 4
    line = likely_line("troubleshooting", [("Cord", 0.9), ("Lightbulb", 0.1), ("Cord-Lightbulb", 0.9)],
                       first="Cord-Lightbulb", marks={"Lightbulb": "skipped for now"})
    assert line is not None and line.replace("\u00a0", " ") == (
        "Most likely causes: Cord–Lightbulb joint 47 %, Cord 47 %, Lightbulb 6 % (skipped for now)")
    assert likely_line("assembly", [("Cord-Plug", 0.9)]) == "Most likely to connect: Cord and Plug\u00a090\u00a0%"


def test_an_llm_reason_fits_an_action_only_when_it_names_its_parts() -> None:
    from causalplan.assist.words import names_action, whole_sentences

    cord = Action(REPLACE, ("Cord",))
    assert names_action("The cord may be damaged.", WALL, cord)
    assert not names_action("The lightbulb has a faulty filament.", WALL, cord)  # names the bulb, not the cord
    assert not names_action("The cord and the lightbulb meet.", WALL, cord)  # argues for another step
    assert names_action("A burnt-out bulb is common.", WALL, Action(REPLACE, ("Lightbulb",)))
    assert not names_action("No light is being produced.", WALL, Action(REPLACE, ("Lightbulb",)))  # the problem, restated
    assert whole_sentences("The cord is old. The bulb has a faulty fil") == "The cord is old."
    assert whole_sentences("The bulb has a faulty fil") is None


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
    assert "The LLM suggested it, and the causal model agrees" in reason
    assert 'The LLM\'s reason: "The bulb may be burnt out."' in reason and "Most likely causes:" in reason
    technical = " ".join(session.reason(explain=True))
    assert "causal model agrees (case 3)" in technical and "Belief:" in technical
    session.answer("n")
    second = session.suggest()  # Backplate is outside the HCM: case 2, its belief raised, greedy acts
    assert second is not None and "case 2" in " ".join(session.reason(explain=True))
    reason = " ".join(session.reason())
    assert str(second.action) != "Replace(Backplate)" and "backplate could be loose" not in reason  # not its reason
    assert 'The LLM suggested "Replace the Backplate"; the causal model weighed that in' in reason
    assert counting.calls == 2
    session.answer("n")
    session.answer("u")
    assert counting.calls == 2  # the replay used the stored answers
    assert session.pending is not None and str(session.pending.action) == str(second.action)
    resumed = AssistSession(store, session.id)
    assert resumed.pending is not None and str(resumed.pending.action) == str(second.action)
    assert resumed.belief is not None and session.belief is not None
    assert resumed.belief.as_dict() == session.belief.as_dict()


def test_no_hidden_steps_a_repeat_or_nonsense_is_replaced_by_the_models_choice(store: AssistStore,
                                                                               tmp_path: Path) -> None:
    """Before, the llm planner's repeats were scored as "wasted (not asked)" steps behind the person's back
    and the session ended after 2 questions. Now each is replaced by the causal model's most likely untried
    step, shown and asked, and the reason says so."""
    spec = _scripted(tmp_path, [
        _answer("Replace", ["Lightbulb"], "bulb"),
        _answer("Replace", ["Lightbulb"], "bulb again"),  # a repeat
        {"nonsense": True},  # unparseable
        _answer("Replace", ["Cord"], "cord"),
    ])
    session = create_session(store, "wall_lamp", "troubleshooting", "llm", {"llm": spec}, seed=0)
    _play(session, "n")
    shown = session.suggest()
    hcm = {a.label for a in session.hcm.attributes}
    assert shown is not None and str(shown.action) != "Replace(Lightbulb)"
    assert shown.action.attribute is not None and shown.action.attribute.label in hcm  # the model's most likely
    reason = " ".join(session.reason())
    assert 'The LLM suggested "Replace the Lightbulb", which was tried already. Nothing is done on your behalf' in reason
    session.answer("n")
    third = session.suggest()
    assert third is not None and third.action.attribute is not None and third.action.attribute not in session.env.tried
    assert "The LLM's answer named no step it can take. Nothing is done on your behalf" in " ".join(session.reason())
    assert [s.answer for s in session.steps] == ["n", "n"]  # nothing answered on the person's behalf
    assert [s.step.kind for s in session.steps] == [StepKind.NEW, StepKind.NEW]
    assert session.reward == -2 and session.n_answered == 2
    resumed = AssistSession(store, session.id)  # the replacement replays from the stored LLM answers
    assert resumed.pending is not None and str(resumed.pending.action) == str(third.action)
    session.answer("u")
    assert [s.answer for s in session.steps] == ["n"]


def test_a_stored_wasted_step_of_an_older_session_still_replays(store: AssistStore, tmp_path: Path) -> None:
    from causalplan.assist.store import StoredStep

    spec = _scripted(tmp_path, [_answer("Replace", ["Lightbulb"], "bulb"), _answer("Replace", ["Lightbulb"], "again"),
                                _answer("Replace", ["Cord"], "cord")])
    session = create_session(store, "wall_lamp", "troubleshooting", "llm", {"llm": spec}, seed=0)
    _play(session, "n")
    decision = session.policy.decide([x.step for x in session.steps])  # the repeat, as the old code stored it
    session.pending = None
    session._apply(decision, "auto")
    session._write_step(session.steps[-1])
    assert isinstance(session.steps[-1], StoredStep) and session.steps[-1].answer == "auto"
    resumed = AssistSession(store, session.id)
    assert [s.answer for s in resumed.steps] == ["n", "auto"] and resumed.history()[1][2] == "wasted (not asked)"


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


def test_why_says_why_an_llm_suggestion_was_not_followed_in_plain_words(store: AssistStore, tmp_path: Path) -> None:
    """`w` for the llm planner's repeat and for an answer naming a part the lamp does not have: what the LLM
    suggested, why it was not followed, and what each answer ruled out — no "case", "repeat", `Replace(...)`."""
    spec = _scripted(tmp_path, [
        _answer("Replace", ["Lightbulb"], "The bulb may be burnt out."),
        _answer("Replace", ["Lightbulb"], "The bulb again."),  # a repeat
        _answer("Replace", ["Switch"], "The switch may be broken."),  # the wall lamp has no switch
    ])
    session = create_session(store, "wall_lamp", "troubleshooting", "llm", {"llm": spec}, seed=1)
    session.suggest()
    session.answer("n")
    session.suggest()
    why = " ".join(session.why())
    assert ('The LLM suggested "Replace the Lightbulb", which you tried at step 1 already, so it was not followed: '
            "nothing is done on your behalf, and the most likely cause left is suggested instead.") in why
    assert "Ruled out by your answers: the Lightbulb (step 1: replacing it did not help)." in why
    session.answer("n")
    session.suggest()
    why = " ".join(session.why())
    assert "could not be followed: it names a part the wall lamp does not have" in why
    assert 'The LLM\'s reason for its suggestion: "The switch may be broken."' in why
    for jargon in ("case", "belief", "repeat", "hallucinated", "Replace(", "attribute"):
        assert jargon not in why, (jargon, why)
