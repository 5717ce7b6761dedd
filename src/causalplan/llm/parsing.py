"""The LLM's answer: its JSON schema (for constrained decoding) and a lenient parser.

The answer asked for is ``{"reasoning": "...", "next_step": {"action": ..., "parts": [...]}}``
(docs/design.md#prompts). :func:`parse_answer` accepts it inside prose or code fences, with part names in
any case or by alias, a ``next_step`` given as ``"Replace(Cord)"``, or ``parts`` as one
string — but it never guesses an action the answer does not name: anything else becomes a
typed :class:`~causalplan.pomdp.actions.InvalidAction`. It never raises.
"""

from __future__ import annotations

import ast
import itertools
import json
import re
from collections.abc import Collection, Iterator
from dataclasses import dataclass
from enum import StrEnum
from typing import Any

from causalplan.objects.attribute import Attribute
from causalplan.objects.object_model import ObjectModel
from causalplan.pomdp.actions import CONNECT, INSPECT, REPLACE, VERBS, AnyAction, InvalidAction
from causalplan.pomdp.problem import Problem
from causalplan.untrusted import valid_text


class FailureClass(StrEnum):
    """What an answer is worth as a policy step: the one class of an answer, fixed when it is parsed
    (:func:`parse_answer` sets :attr:`ParsedAnswer.failure`) and stored with the step's LLM call
    (``LLMCall.failure``); an :class:`~causalplan.pomdp.actions.InvalidAction`'s ``reason`` is its value.

    The hybrid (``llm+hcm``) changes one class after parsing: a valid new answer that case 2
    overrode (the greedy action on B after the update is another action) becomes
    ``ok-but-overridden``; case 2 re-picking the answer's own action keeps ``ok-new``; case 1
    answers are never valid new ones (case 1 ⇔ the attribute is not in B ⇔ tried or no action),
    so they keep their class (``repeat``, ``hallucinated-part``, ...); case 3 answers are ``ok-new``.
    Records stored before this enum was the only one carry the parser's older words in ``status``
    (``ok``, ``unknown_part``, ``wrong_arity``…); :mod:`causalplan.planners.record` reads them.
    """

    OK_NEW = "ok-new"  # a valid action not tried before (executed as is)
    REPEAT = "repeat"  # a valid action already taken (still an action: the environment scores the repeat)
    HALLUCINATED_PART = "hallucinated-part"  # names a part the object does not have
    WRONG_ARITY = "wrong-arity"  # the wrong number of parts for the verb
    WRONG_VERB = "wrong-verb"  # a verb of the other task / that does not act on the attribute
    UNPARSEABLE = "unparseable"  # text, but no action found in it
    EMPTY = "empty"  # no text at all, or a refusal (finish_reason content_filter, "I'm sorry, ...")
    TRUNCATED = "truncated"  # cut at the token limit (finish_reason length) before it named a valid action
    OK_BUT_OVERRIDDEN = "ok-but-overridden"  # valid and new, but the hybrid's case 2 executed another action


#: Classes of a usable answer (a valid action not tried before), overridden or not.
VALID_NEW_CLASSES = (FailureClass.OK_NEW, FailureClass.OK_BUT_OVERRIDDEN)
#: Classes of an answer that names an action of the task (the parse gives an Action, not an InvalidAction).
ACTION_CLASSES = (FailureClass.OK_NEW, FailureClass.REPEAT)

#: The opening of a refusal ("I'm sorry, but I can't help with that").
_REFUSAL = re.compile(
    r"^\W*(i'?m sorry|i am sorry|sorry,|i can(?:no|')t (?:help|assist|comply)|i cannot (?:help|assist|comply)|"
    r"i(?: a|')m (?:not able|unable) to (?:help|assist))",
    re.IGNORECASE,
)


def failure_class(found: FailureClass | str, raw: str | None = "", finish_reason: str | None = None) -> FailureClass:
    """The class of an answer from what the parser found in it (``found``), its text and finish reason.

    A cut answer (``truncated``) stays ``truncated`` even when its text is empty (a reasoning model
    that spent the limit thinking); an answer with no text, or an unparseable one that opens as a
    refusal or was stopped by a content filter, is ``empty``; the rest are what the parser found.
    """
    found = FailureClass(found)
    if found is FailureClass.UNPARSEABLE:
        text = (raw or "").strip()
        if not text or finish_reason == "content_filter" or _REFUSAL.match(text):
            return FailureClass.EMPTY
    return found


#: The number of parts each verb takes.
ARITY = {CONNECT: 2, INSPECT: 2, REPLACE: 1}

REASONING_MAX_CHARS = 200

#: How much reasoning an answer carries (planner option ``reasoning``): ``full`` (the paper's
#: prompt), ``short`` (a few words, at most :data:`SHORT_REASONING_MAX_CHARS`) or ``none``
#: (the action only: about 15 completion tokens under constrained decoding).
REASONING_MODES = ("full", "short", "none")
SHORT_REASONING_MAX_CHARS = 40


@dataclass(frozen=True)
class ParsedAnswer:
    """The outcome of parsing one answer.

    ``action`` is an :class:`Action` (``failure`` ``ok-new``, or ``repeat`` when it was already
    tried — still an action, the environment scores the repeat) or an :class:`InvalidAction`
    whose ``reason`` is the class. ``named`` is the action as the answer named it
    (``Replace(Socket)``), for the prompt history; None if it named none.
    """

    action: AnyAction
    failure: FailureClass
    reasoning: str | None = None
    named: str | None = None

    @property
    def attribute(self) -> Attribute | None:
        return self.action.attribute


# ----- the schema for constrained decoding ---------------------------------------------
def answer_schema(
    problem: Problem,
    reasoning_max_chars: int | None = REASONING_MAX_CHARS,
    reasoning_mode: str = "full",
    untried: Collection[Attribute] | None = None,
) -> dict[str, Any]:
    """JSON schema of an answer for ``problem``: the task's verbs, its part names as an enum,
    and the arity fixed per verb (``Replace`` one part; ``Connect``/``Inspect…`` two
    different parts, as one of the object's pairs in part order).

    ``reasoning_max_chars`` bounds the reasoning string, which bounds the cost of a step;
    ``reasoning_mode`` ``short`` bounds it by :data:`SHORT_REASONING_MAX_CHARS` too, ``none``
    leaves the field out (:data:`REASONING_MODES`).

    ``untried`` (planner option ``mask: tried``): the enums list only the actions on these
    attributes, so a constrained answer cannot name an action already taken.
    """
    if untried is not None:
        return _masked_schema(problem, reasoning_max_chars, reasoning_mode, untried)
    if reasoning_mode not in REASONING_MODES:
        raise ValueError(f"reasoning must be one of {', '.join(REASONING_MODES)}, got {reasoning_mode!r}")
    obj = problem.object
    options = []
    for verb in problem.verbs:
        if ARITY[verb] == 1:
            parts: dict[str, Any] = {
                "type": "array",
                "items": {"type": "string", "enum": list(obj.parts)},
                "minItems": 1,
                "maxItems": 1,
            }
        else:
            parts = {"enum": [list(p.parts) for p in obj.pairs]}
        options.append(
            {
                "type": "object",
                "properties": {"action": {"const": verb}, "parts": parts},
                "required": ["action", "parts"],
            }
        )
    next_step = options[0] if len(options) == 1 else {"anyOf": options}
    if reasoning_mode == "none":
        return {"type": "object", "properties": {"next_step": next_step}, "required": ["next_step"]}
    reasoning: dict[str, Any] = {"type": "string"}
    if reasoning_mode == "short":
        reasoning_max_chars = min(SHORT_REASONING_MAX_CHARS, reasoning_max_chars or SHORT_REASONING_MAX_CHARS)
    if reasoning_max_chars is not None:
        reasoning["maxLength"] = reasoning_max_chars
    return {
        "type": "object",
        "properties": {"reasoning": reasoning, "next_step": next_step},
        "required": ["reasoning", "next_step"],
    }


def _masked_schema(
    problem: Problem, reasoning_max_chars: int | None, reasoning_mode: str, untried: Collection[Attribute]
) -> dict[str, Any]:
    """:func:`answer_schema` with the parts enums cut to the untried actions (verbs with none left out)."""
    full = answer_schema(problem, reasoning_max_chars, reasoning_mode)
    by_verb: dict[str, list[list[str]]] = {}
    for att in problem.attributes:
        if att in untried:
            by_verb.setdefault(problem.action_for(att).verb, []).append(list(att.parts))
    options = []
    for verb in problem.verbs:
        if verb in by_verb:
            parts = {"enum": by_verb[verb]}
            options.append({"type": "object", "properties": {"action": {"const": verb}, "parts": parts},
                            "required": ["action", "parts"]})
    if options:
        full["properties"]["next_step"] = options[0] if len(options) == 1 else {"anyOf": options}
    return full


# ----- finding the JSON ------------------------------------------------------------------
_FENCE = re.compile(r"```(?:json|JSON)?\s*(.*?)```", re.DOTALL)
_CALL = re.compile(r"([A-Za-z][A-Za-z_]{2,60})\s*\(([^()]{1,200})\)")


def json_candidates(text: str) -> Iterator[Any]:
    """Values decoded from the text, the whole text first, then code fences, then each ``{...}``; their strings
    valid Unicode (:func:`_valid_strings`)."""
    for value in _decoded(text):
        valid = _valid_strings(value, text)
        if valid is not None:
            yield valid


def _decoded(text: str) -> Iterator[Any]:
    stripped = text.strip()
    for chunk in [stripped, *_FENCE.findall(text)]:
        try:
            yield json.loads(chunk)
        except (ValueError, RecursionError):
            pass
    decoder = json.JSONDecoder()
    for m in itertools.islice(re.finditer(r"\{", text), 200):
        try:
            value, _ = decoder.raw_decode(text, m.start())
        except (ValueError, RecursionError):
            continue
        yield value
    # A Python-style dict ({'next_step': ...}), as some models print: one try, first { to last }.
    start, end = text.find("{"), text.rfind("}")
    if 0 <= start < end and ("'next_step'" in text or "'action'" in text):
        try:
            yield ast.literal_eval(text[start : end + 1])
        except (ValueError, SyntaxError, MemoryError, RecursionError, TypeError):
            pass


def _valid_strings(value: Any, text: str) -> Any:
    """``value`` with each lone surrogate in its strings made U+FFFD (:func:`~causalplan.untrusted.valid_text`):
    an answer's ``"\\ud800"`` decodes to one, which would end in the next prompt, the store and the trace, none
    of which can encode it. None: a value that cannot be made so (not JSON-like), dropped."""
    if "\\u" not in text and "\\U" not in text:  # no escape, no surrogate (the answer's text itself is valid)
        return value
    try:
        return json.loads(valid_text(json.dumps(value, ensure_ascii=False)))
    except (TypeError, ValueError, RecursionError):
        return None


def _find_step(value: Any) -> tuple[Any, str | None] | None:
    """The ``next_step`` part of a decoded answer (and its reasoning), or None."""
    if not isinstance(value, dict):
        return None
    lowered = {str(k).strip().lower(): v for k, v in value.items()}
    reasoning = lowered.get("reasoning")
    reasoning = reasoning if isinstance(reasoning, str) else None
    for key in ("next_step", "nextstep", "next step", "step"):
        if key in lowered:
            return lowered[key], reasoning
    if "action" in lowered:
        return value, reasoning
    return None


# ----- names -----------------------------------------------------------------------------
def _norm(s: str) -> str:
    return re.sub(r"[\s_\-]+", "", s).lower()


_VERB_NAMES = {_norm(v): v for v in VERBS} | {"inspect": INSPECT, "inspectandcorrect": INSPECT}


def _resolve_verb(name: str) -> str | None:
    return _VERB_NAMES.get(_norm(name))


def find_part_loosely(obj: ObjectModel, name: str) -> str | None:
    """The part ``name`` names: a part name or alias in any case, else the one part with a name or
    alias equal to it once spaces, underscores and hyphens are dropped (``Lamp body``, ``lamp-body``
    → ``Lamp_body``); None when none or several do. Used for the planning answers and elicited models."""
    found = obj.find_part(name)
    if found is None:
        key = _norm(name)
        matches = {part for alias, part in obj.aliases.items() if _norm(alias) == key}
        found = matches.pop() if len(matches) == 1 else None
    return found


def _resolve_part(problem: Problem, name: str) -> str | None:
    return find_part_loosely(problem.object, name.strip().strip("'\"` ").strip())


def _split_parts(value: Any) -> list[str] | None:
    if isinstance(value, str):
        return [p for p in re.split(r"\s*(?:,|;|\band\b|&)\s*", value) if p.strip()]
    if isinstance(value, list | tuple) and all(isinstance(p, str) for p in value):
        return list(value)
    return None


# ----- the parser ----------------------------------------------------------------------
def _invalid(failure: FailureClass, detail: str, reasoning: str | None = None, named: str | None = None) -> ParsedAnswer:
    return ParsedAnswer(InvalidAction(failure, detail[:200]), failure, reasoning, named)


def _from_call(text: str) -> tuple[str, list[str]] | None:
    """``Verb(a, b)`` written as text."""
    m = _CALL.fullmatch(text.strip().strip("'\"` ").strip())
    if not m:
        return None
    return m.group(1).strip(), [p for p in m.group(2).split(",") if p.strip()]


def build_action(
    problem: Problem,
    verb_name: str,
    part_names: list[str],
    tried: Collection[Attribute] = (),
    reasoning: str | None = None,
) -> ParsedAnswer:
    """The action ``verb_name(part_names)`` checked against ``problem``."""
    named = f"{verb_name}({', '.join(p.strip() for p in part_names)})"[:200]
    verb = _resolve_verb(verb_name)
    if verb is None or verb not in problem.verbs:
        return _invalid(FailureClass.WRONG_VERB, f"{verb_name!r} is not one of {', '.join(problem.verbs)}", reasoning, named)
    parts = []
    for name in part_names:
        part = _resolve_part(problem, name)
        if part is None:
            return _invalid(FailureClass.HALLUCINATED_PART, f"{name.strip()!r}", reasoning, named)
        parts.append(part)
    if len(parts) != ARITY[verb] or len(set(parts)) != len(parts):
        want = "one part" if ARITY[verb] == 1 else "two different parts"
        return _invalid(FailureClass.WRONG_ARITY, f"{verb} takes {want}, got {len(parts)}: {', '.join(parts)}", reasoning, named)
    attribute = problem.object.attribute(*parts)
    action = problem.action_for(attribute)
    if action.verb != verb:  # cannot happen for the two built-in tasks; kept for user tasks
        return _invalid(FailureClass.WRONG_VERB, f"{verb} does not act on {attribute.label}", reasoning, named)
    found = FailureClass.REPEAT if attribute in tried else FailureClass.OK_NEW
    return ParsedAnswer(action, found, reasoning, str(action))


def _parse_step(problem: Problem, step: Any, tried: Collection[Attribute], reasoning: str | None) -> ParsedAnswer:
    if isinstance(step, str):
        call = _from_call(step)
        if call is None:
            return _invalid(FailureClass.UNPARSEABLE, f"next_step {step!r} is not an action", reasoning)
        return build_action(problem, call[0], call[1], tried, reasoning)
    if not isinstance(step, dict):
        return _invalid(FailureClass.UNPARSEABLE, f"next_step is a {type(step).__name__}", reasoning)
    fields = {str(k).strip().lower(): v for k, v in step.items()}
    verb = fields.get("action")
    if not isinstance(verb, str) or not verb.strip():
        return _invalid(FailureClass.UNPARSEABLE, "next_step has no action", reasoning)
    parts = _split_parts(fields.get("parts", fields.get("part")))
    if parts is None:
        call = _from_call(verb)  # {"action": "Replace(Cord)"}
        if call is None:
            return _invalid(FailureClass.UNPARSEABLE, "next_step has no list of parts", reasoning)
        return build_action(problem, call[0], call[1], tried, reasoning)
    return build_action(problem, verb, parts, tried, reasoning)


def parse_answer(
    text: str, problem: Problem, tried: Collection[Attribute] = (), *, finish_reason: str | None = None
) -> ParsedAnswer:
    """The action an answer names, or a typed invalid result, with the answer's class. Never raises.

    ``tried`` are the attributes already acted on: an action on one of them parses as
    ``repeat``. ``finish_reason`` is the backend's: ``length`` (cut at the token limit) makes an
    answer that names no valid action ``truncated`` (the detail keeps what parsing found), so a
    limit set too low is told apart from a wrong answer; an answer with no text, a refusal or
    ``content_filter`` is ``empty`` (:func:`failure_class`).
    """
    try:
        parsed = _parse(str(text), problem, tried)
    except Exception as exc:  # the contract: garbage in, typed result out
        parsed = _invalid(FailureClass.UNPARSEABLE, f"{type(exc).__name__}: {exc}")
    if finish_reason == "length" and parsed.failure not in ACTION_CLASSES:
        detail = getattr(parsed.action, "detail", "")
        return _invalid(FailureClass.TRUNCATED, f"cut at the token limit: {detail}", parsed.reasoning, parsed.named)
    failure = failure_class(parsed.failure, str(text), finish_reason)
    if failure is not parsed.failure:  # empty: the action says so too
        detail = getattr(parsed.action, "detail", "")
        return _invalid(failure, detail, parsed.reasoning, parsed.named)
    return parsed


def _parse(text: str, problem: Problem, tried: Collection[Attribute]) -> ParsedAnswer:
    if not text.strip():
        return _invalid(FailureClass.UNPARSEABLE, "empty answer")
    saw_json = False
    for value in json_candidates(text[:50_000]):
        saw_json = True
        found = _find_step(value)
        if found is not None:
            return _parse_step(problem, found[0], tried, found[1])
    # No JSON answer: accept a prose answer only if it names exactly one action call.
    calls = {(m.group(1), m.group(2).strip()) for m in _CALL.finditer(text[:20_000]) if _resolve_verb(m.group(1))}
    if len(calls) == 1:
        verb, args = calls.pop()
        return build_action(problem, verb, [p for p in args.split(",") if p.strip()], tried)
    why = "no JSON object with a next_step" if saw_json or "{" in text else "no JSON answer"
    if len(calls) > 1:
        why += f"; the text names {len(calls)} different actions"
    return _invalid(FailureClass.UNPARSEABLE, why)
