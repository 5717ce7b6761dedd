"""Lenient answer parsing: typed results, never raises, never guesses."""

from __future__ import annotations

import json

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from causalplan import assembly_problem, load_object, troubleshooting_problem
from causalplan.llm.parsing import ParseStatus, answer_schema, parse_answer
from causalplan.pomdp.actions import Action, InvalidAction

LAMP = load_object("wall_lamp")
TS = troubleshooting_problem(LAMP, "Lightbulb")
AS = assembly_problem(LAMP)


def answer(action, parts, reasoning="because"):
    return json.dumps({"reasoning": reasoning, "next_step": {"action": action, "parts": parts}})


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        (answer("Replace", ["Cord"]), "Replace(Cord)"),
        (
            answer("Inspect_and_correct_if_necessary", ["lightbulb", "LAMP_BODY"]),
            "Inspect_and_correct_if_necessary(Lamp_body, Lightbulb)",
        ),
        (
            answer("inspect and correct if necessary", ["Lamp body", "cord"]),
            "Inspect_and_correct_if_necessary(Lamp_body, Cord)",
        ),
        ("Here is my answer:\n```json\n" + answer("Replace", ["lightbulb"]) + "\n```\nGood luck!", "Replace(Lightbulb)"),
        ("I think " + answer("Replace", "Cord") + " is best.", "Replace(Cord)"),
        ('{"next_step": "Replace(Cord)"}', "Replace(Cord)"),
        ('{"next_step": {"action": "Replace(Cord)"}}', "Replace(Cord)"),
        ('{"action": "Replace", "parts": ["Cord"]}', "Replace(Cord)"),
        ("{'reasoning': 'x', 'next_step': {'action': 'Replace', 'parts': ['Cord']}}", "Replace(Cord)"),
        ("My suggestion: Replace(Lightbulb).", "Replace(Lightbulb)"),
    ],
)
def test_lenient_forms(text, expected):
    parsed = parse_answer(text, TS)
    assert parsed.status == ParseStatus.OK, parsed
    assert str(parsed.action) == expected


@pytest.mark.parametrize(
    ("text", "status"),
    [
        ("", ParseStatus.UNPARSEABLE),
        ("I am not sure what to do.", ParseStatus.UNPARSEABLE),
        ('{"reasoning": "hmm"}', ParseStatus.UNPARSEABLE),
        ("First Replace(Cord), then Replace(Lightbulb).", ParseStatus.UNPARSEABLE),  # two actions: no guessing
        (answer("Replace", ["Socket"]), ParseStatus.UNKNOWN_PART),
        (answer("Replace", ["Cord", "Lightbulb"]), ParseStatus.WRONG_ARITY),
        (answer("Inspect_and_correct_if_necessary", ["Cord"]), ParseStatus.WRONG_ARITY),
        (answer("Inspect_and_correct_if_necessary", ["Cord", "cord"]), ParseStatus.WRONG_ARITY),
        (answer("Connect", ["Cord", "Lightbulb"]), ParseStatus.WRONG_VERB),
        (answer("Unplug", ["Cord"]), ParseStatus.WRONG_VERB),
    ],
)
def test_typed_invalid_results(text, status):
    parsed = parse_answer(text, TS)
    assert parsed.status == status
    assert isinstance(parsed.action, InvalidAction) and parsed.action.reason == status
    assert parsed.attribute is None


def test_named_is_kept_for_the_history():
    assert parse_answer(answer("Replace", ["Socket"]), TS).named == "Replace(Socket)"


def test_repeat_is_an_action_with_status_repeat():
    parsed = parse_answer(answer("Replace", ["Cord"]), TS, tried={LAMP.attribute("Cord")})
    assert parsed.status == ParseStatus.REPEAT and parsed.action == Action("Replace", ("Cord",))


def test_assembly_verbs():
    assert str(parse_answer(answer("Connect", ["cord", "lightbulb"]), AS).action) == "Connect(Lightbulb, Cord)"
    assert parse_answer(answer("Replace", ["Cord"]), AS).status == ParseStatus.WRONG_VERB


@settings(max_examples=300, deadline=None)
@given(st.text(max_size=400))
def test_never_raises_on_garbage_text(text):
    parsed = parse_answer(text, TS)
    assert parsed.status in set(ParseStatus)


json_values = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats(allow_nan=True) | st.text(max_size=20),
    lambda inner: (
        st.lists(inner, max_size=4)
        | st.dictionaries(
            st.sampled_from(["next_step", "action", "parts", "reasoning", "x", "Action", "Parts"]), inner, max_size=4
        )
    ),
    max_leaves=20,
)


@settings(max_examples=300, deadline=None)
@given(json_values)
def test_never_raises_on_garbage_json(value):
    text = json.dumps(value)
    parsed = parse_answer(text, TS)
    if parsed.status == ParseStatus.OK:  # whatever parsed must be an action of the task
        assert parsed.action in TS.actions


@settings(max_examples=100, deadline=None)
@given(st.sampled_from(TS.actions), st.booleans(), st.text(max_size=50))
def test_every_action_round_trips(action, shout, reasoning):
    parts = [p.upper() if shout else p.lower() for p in reversed(action.parts)]
    assert parse_answer(answer(action.verb, parts, reasoning), TS).action == action


def test_schema_fixes_arity_and_parts():
    schema = answer_schema(TS)
    options = schema["properties"]["next_step"]["anyOf"]
    verbs = {o["properties"]["action"]["const"]: o["properties"]["parts"] for o in options}
    assert verbs["Replace"]["items"]["enum"] == list(LAMP.parts)
    assert verbs["Replace"]["minItems"] == verbs["Replace"]["maxItems"] == 1
    assert len(verbs["Inspect_and_correct_if_necessary"]["enum"]) == LAMP.n_pairs
    assert answer_schema(AS)["properties"]["next_step"]["properties"]["action"]["const"] == "Connect"
