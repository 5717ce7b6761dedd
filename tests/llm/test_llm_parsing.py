"""Lenient answer parsing: typed results, never raises, never guesses."""

from __future__ import annotations

import json
import re

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from causalplan import assembly_problem, load_object, troubleshooting_problem
from causalplan.llm.parsing import FailureClass, answer_schema, find_part_loosely, parse_answer
from causalplan.pomdp.actions import VERBS, Action, InvalidAction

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
    assert parsed.failure == FailureClass.OK_NEW, parsed
    assert str(parsed.action) == expected


@pytest.mark.parametrize(
    ("text", "status"),
    [
        ("", FailureClass.EMPTY),  # no text: empty, fixed when it is parsed
        ("I am not sure what to do.", FailureClass.UNPARSEABLE),
        ('{"reasoning": "hmm"}', FailureClass.UNPARSEABLE),
        ("First Replace(Cord), then Replace(Lightbulb).", FailureClass.UNPARSEABLE),  # two actions: no guessing
        (answer("Replace", ["Socket"]), FailureClass.HALLUCINATED_PART),
        (answer("Replace", ["Cord", "Lightbulb"]), FailureClass.WRONG_ARITY),
        (answer("Inspect_and_correct_if_necessary", ["Cord"]), FailureClass.WRONG_ARITY),
        (answer("Inspect_and_correct_if_necessary", ["Cord", "cord"]), FailureClass.WRONG_ARITY),
        (answer("Connect", ["Cord", "Lightbulb"]), FailureClass.WRONG_VERB),
        (answer("Unplug", ["Cord"]), FailureClass.WRONG_VERB),
    ],
)
def test_typed_invalid_results(text, status):
    parsed = parse_answer(text, TS)
    assert parsed.failure == status
    assert isinstance(parsed.action, InvalidAction) and parsed.action.reason == status
    assert parsed.attribute is None


def test_named_is_kept_for_the_history():
    assert parse_answer(answer("Replace", ["Socket"]), TS).named == "Replace(Socket)"


def test_repeat_is_an_action_with_status_repeat():
    parsed = parse_answer(answer("Replace", ["Cord"]), TS, tried={LAMP.attribute("Cord")})
    assert parsed.failure == FailureClass.REPEAT and parsed.action == Action("Replace", ("Cord",))


def test_assembly_verbs():
    assert str(parse_answer(answer("Connect", ["cord", "lightbulb"]), AS).action) == "Connect(Lightbulb, Cord)"
    assert parse_answer(answer("Replace", ["Cord"]), AS).failure == FailureClass.WRONG_VERB


@pytest.mark.parametrize(
    ("text", "status", "action"),
    [
        ("\x00\x01\x02", FailureClass.UNPARSEABLE, None),
        ("🙂" * 100, FailureClass.UNPARSEABLE, None),
        ("[[[[" * 5000, FailureClass.UNPARSEABLE, None),  # deeper than the JSON decoder's recursion limit
        ("{" * 5000, FailureClass.UNPARSEABLE, None),
        ("{{}}", FailureClass.UNPARSEABLE, None),
        ('"]}"', FailureClass.UNPARSEABLE, None),
        ("null", FailureClass.UNPARSEABLE, None),
        ("42", FailureClass.UNPARSEABLE, None),
        ('["Replace", "Cord"]', FailureClass.UNPARSEABLE, None),  # a list is not an answer
        ('{"next_step": null}', FailureClass.UNPARSEABLE, None),
        ('{"next_step": 5}', FailureClass.UNPARSEABLE, None),
        ('{"next_step": {"action": ""}}', FailureClass.UNPARSEABLE, None),
        ('{"next_step": {"action": "Replace"}}', FailureClass.UNPARSEABLE, None),
        ('{"next_step": {"action": "Replace", "parts": [1]}}', FailureClass.UNPARSEABLE, None),
        ('{"next_step": {"action": "Replace", "parts": []}}', FailureClass.WRONG_ARITY, None),
        ('{"next_step": {"action": "Replace", "parts": "cord and lightbulb"}}', FailureClass.WRONG_ARITY, None),
        ('{"next_step": "Replace(Socket)"}', FailureClass.HALLUCINATED_PART, None),
        ("Replace()", FailureClass.UNPARSEABLE, None),
        ("Replace(Cord", FailureClass.UNPARSEABLE, None),
        ("Replace(Lamp_bod)", FailureClass.HALLUCINATED_PART, None),  # no fuzzy matching
        ("Connect(Cord, Lightbulb)", FailureClass.WRONG_VERB, None),
        ("x" * 60_000 + "Replace(Cord)", FailureClass.UNPARSEABLE, None),  # prose is searched for calls only so far
        ('"Replace(Cord)"', FailureClass.OK_NEW, "Replace(Cord)"),  # a JSON string: read as prose
        ("Replace(Cord) Replace(Cord)", FailureClass.OK_NEW, "Replace(Cord)"),  # the same call twice is one action
        ("replace(lamp body)", FailureClass.OK_NEW, "Replace(Lamp_body)"),
        ('{"next_step": {"action": "Replace", "parts": ["Cord"]}', FailureClass.OK_NEW, "Replace(Cord)"),  # unclosed outer
    ],
)
def test_garbage_is_classified(text, status, action):
    parsed = parse_answer(text, TS)
    assert parsed.failure == status, parsed
    if action is None:
        assert isinstance(parsed.action, InvalidAction) and parsed.action.reason == status
    else:
        assert str(parsed.action) == action


# Names under which parse_answer may recognise each part: its name and aliases, compared as the
# parser compares them (case, spaces, "_" and "-" ignored).
def _norm(s: str) -> str:
    return re.sub(r"[\s_\-]+", "", s).lower()


PART_KEYS = {p: {_norm(p)} | {_norm(a) for a, q in LAMP.aliases.items() if q == p} for p in LAMP.parts}
# Words that look like parts but are none of the lamp's (nor contain one).
DECOYS = ["Socket", "Switch", "Lamp", "Bulb", "Plug", "Wire", "Shade", "Cor", "Back_plat", "Lightbul"]
# No backslashes or quotes in the filler: a JSON or Python escape ("\\u0063ord") or two adjacent
# Python strings ('co' 'rd') could spell a part name that the raw text does not contain.
filler = st.text(st.characters(exclude_characters="\\'\"", exclude_categories=("Cs",)), max_size=40)
# Mostly the task's verbs with one or two names, so that many answers parse as actions.
verbs = st.sampled_from([*TS.verbs, "replace", "inspect"]) | st.sampled_from([*VERBS, "Unplug", "Fix", ""])
name = st.sampled_from([*LAMP.parts, "lamp body", "CORD"]) | st.sampled_from(DECOYS)
names = st.lists(name, min_size=1, max_size=2) | st.lists(name, max_size=3)


@st.composite
def answer_like(draw) -> str:
    """Filler around an answer in one of the forms the parser reads, naming parts or decoys."""
    verb, parts = draw(verbs), draw(names)
    form = draw(st.sampled_from(["json", "fenced", "call", "python", "step_string", "none"]))
    body = {
        "json": answer(verb, parts),
        "fenced": "```json\n" + answer(verb, parts) + "\n```",
        "call": f"{verb}({', '.join(parts)})",
        "python": str({"next_step": {"action": verb, "parts": parts}}),
        "step_string": json.dumps({"next_step": f"{verb}({', '.join(parts)})"}),
        "none": "",
    }[form]
    return draw(filler) + body + draw(filler)


@settings(max_examples=400, deadline=None)
@given(answer_like(), st.sets(st.sampled_from(TS.attributes), max_size=8))
def test_an_action_is_only_read_from_names_in_the_text(text, tried):
    """OK or REPEAT only if the text names every part of the action (by name or alias); so a text
    naming no part of the object is never read as an action — the parser does not guess."""
    parsed = parse_answer(text, TS, tried=tried)
    if parsed.failure in (FailureClass.OK_NEW, FailureClass.REPEAT):
        assert isinstance(parsed.action, Action) and parsed.action in TS.actions
        flat = _norm(text)
        assert all(any(k in flat for k in PART_KEYS[p]) for p in parsed.action.parts), (text, parsed)
        assert (parsed.failure == FailureClass.REPEAT) == (parsed.action.attribute in tried)
    else:
        assert isinstance(parsed.action, InvalidAction) and parsed.action.reason == parsed.failure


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
    if parsed.failure == FailureClass.OK_NEW:  # whatever parsed must be an action of the task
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


def test_an_answer_cut_at_the_token_limit_is_truncated():
    cut = answer("Replace", ["Lightbulb"])[:30]
    parsed = parse_answer(cut, TS, finish_reason="length")
    assert parsed.failure == FailureClass.TRUNCATED and isinstance(parsed.action, InvalidAction)
    assert parsed.action.reason == "truncated" and "token limit" in parsed.action.detail
    assert parse_answer(cut, TS).failure == FailureClass.UNPARSEABLE  # not cut: an ordinary unparseable answer
    # a cut answer that still names a valid action is that action
    whole = answer("Replace", ["Lightbulb"]) + ' and some trailing reasoning that was cut'
    assert parse_answer(whole, TS, finish_reason="length").failure == FailureClass.OK_NEW


def test_part_names_match_loosely_but_only_one_part(tmp_path):
    """Case, spaces, "_" and "-" are ignored (``Lamp body`` is ``Lamp_body``), for aliases too, and a name
    several parts would match is no part: what the removed ``re.sub`` spelling of the name gave, and more."""
    for name in ("Lamp body", "lamp-body", "LAMP  BODY", " lamp_body ", "Lamp - body", "lampbody", "LampBody"):
        assert find_part_loosely(LAMP, name) == "Lamp_body", name
        assert str(parse_answer(answer("Replace", [name]), TS).action) == "Replace(Lamp_body)", name
    assert find_part_loosely(LAMP, "Lamp_bod") is None  # no fuzzy matching beyond that
    from causalplan.objects.loader import _catalogue_file

    yaml_text = _catalogue_file("wall_lamp").read_text(encoding="utf-8").replace("aliases: [cord]", "aliases: [power_cord]")
    yaml_text = yaml_text.replace("aliases: [backplate]", "aliases: [back_plate, cordpower]")
    path = tmp_path / "lamp.yaml"
    path.write_text(yaml_text.replace("name: wall_lamp", "name: alias_lamp"), encoding="utf-8")
    obj = load_object(str(path))
    assert find_part_loosely(obj, "power cord") == "Cord" and find_part_loosely(obj, "Back-Plate") == "Backplate"
    assert find_part_loosely(obj, "power_cord") == "Cord" and find_part_loosely(obj, "cord power") == "Backplate"
    problem = troubleshooting_problem(obj, "Cord")
    assert str(parse_answer(answer("Replace", ["Power Cord"]), problem).action) == "Replace(Cord)"
