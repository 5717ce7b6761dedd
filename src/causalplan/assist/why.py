"""The answer to "why?" (``w`` in the terminal, "Why this step?" on the web page), in plain words made
from the causal model and the answers so far: what the step's parts do and how a fault there would
explain the problem (or, assembling, what the causal model expects to connect), what each answer ruled
out or set aside, what the LLM suggested and why it was or was not followed, why this one of several
equally likely causes comes first, and the likely causes — the same numbers as the step's view.

The paper's terms (case, belief, the raw answer) stay behind the explicit "more" choice
(:func:`causalplan.assist.explain.explain_lines`).
"""

from __future__ import annotations

import re
from typing import TYPE_CHECKING

from causalplan.assist.record import AUTO, offered_again
from causalplan.assist.words import (
    likely_line,
    model_words,
    names_action,
    part_words,
    plain_action,
    plain_label,
    shares,
    tied,
    verb_phrase,
    whole_sentences,
)
from causalplan.llm.parsing import FailureClass, parse_answer
from causalplan.objects import Attribute, Task
from causalplan.planners.base import Decision
from causalplan.planners.record import GreedyLog, HybridLog, LLMCall, LLMLog, POMCPLog
from causalplan.pomdp.actions import INSPECT, Action

if TYPE_CHECKING:
    from causalplan.assist.session_view import SessionView

#: How the words call an LLM answer that named no action at all.
NO_STEP = "no step"
#: Why an LLM answer could not be followed, by its class.
FAILURE_WORDS = {
    FailureClass.REPEAT: "it was tried already",
    FailureClass.HALLUCINATED_PART: "it names a part the {object} does not have",
    FailureClass.WRONG_ARITY: "it names the wrong number of parts for its action",
    FailureClass.WRONG_VERB: "its action is not one this task uses",
    FailureClass.UNPARSEABLE: "it could not be read as a step",
    FailureClass.EMPTY: "it was empty",
    FailureClass.TRUNCATED: "it was cut off before it named a step",
}


def _the(label: str, task: Task) -> str:
    """``the Lightbulb``, ``the Lightbulb–Cord joint`` (troubleshooting), ``the Cord and the Plug`` (assembly)."""
    parts = label.split("-")
    if task is Task.ASSEMBLY and len(parts) == 2:
        return f"the {part_words(parts[0])} and the {part_words(parts[1])}"
    return f"the {plain_label(label, task)}"


def _and(items: list[str]) -> str:
    """``a``, ``a and b``, ``a, b and c``; items that have "and" in them (``the Cord and the Plug``) are
    separated by semicolons."""
    if len(items) == 1:
        return items[0]
    if any(" and " in item for item in items):
        return "; ".join(items)
    return ", ".join(items[:-1]) + " and " + items[-1]


def _what_it_does(session: SessionView, attr: Attribute) -> str | None:
    """``What it does: the Cord supplies electricity.`` from the object file's part functions."""
    said = [f"the {part_words(p)} {verb_phrase(session.obj.part_functions.get(p, ''))}" for p in attr.parts
            if session.obj.part_functions.get(p, "").strip()]
    if not said:
        return None
    where = ""
    if attr.is_pair:
        where = ("; this step looks at where they meet" if session.task is Task.TROUBLESHOOTING
                 else "; this step joins them")
    return f"What {'they do' if attr.is_pair else 'it does'}: {_and(said)}{where}."


def _chain(session: SessionView, attr: Attribute) -> str:
    """How the step's cause would explain the problem, and what the causal model names."""
    obj, task = session.obj, session.task
    named = [a.label for a in obj.attributes(task) if a in session.hcm.attributes]
    listed = _and([_the(k, task) for k in named]) if named else ""
    model = f"the causal model ({session.hcm.name})"
    purpose = f"The {obj.display_name} is meant to {obj.function.strip().rstrip('.').lower()}" if obj.function.strip() else ""
    if task is Task.TROUBLESHOOTING:
        problem = obj.problem.strip().rstrip(".")
        head = f'{purpose}; the problem is: "{problem}".' if purpose else f'The problem is: "{problem}".'
        if attr in session.hcm.attributes:
            fault = "a fault there" if not attr.is_pair else "a bad contact where they meet"
            return (f"{head} {model.capitalize()} names {len(named)} cause{'s' * (len(named) != 1)} of it ({listed}); "
                    f"this is one of them: {fault} would explain it.")
        if named:
            return (f"{head} {model.capitalize()} names {len(named)} cause{'s' * (len(named) != 1)} of it ({listed}); "
                    "this is not one of them, but it could still be the cause.")
        return f"{head} {model.capitalize()} names no cause of it, so every part and joint is as likely."
    head = f"{purpose}; assembling it means connecting its parts." if purpose else "Assembling it means connecting its parts."
    if attr in session.hcm.attributes:
        many = "s" * (len(named) != 1)
        return f"{head} {model.capitalize()} expects {len(named)} connection{many} ({listed}); this is one of them."
    return f"{head} {model.capitalize()} does not expect this connection, but it could still be one."


def _answers(session: SessionView) -> list[str]:
    """What each answer so far ruled out, found or set aside, by step."""
    task = session.task
    last: dict[str, tuple[str, int, str]] = {}
    for s in session.steps:
        if s.step.attribute is not None:
            last[s.step.attribute] = (s.answer, s.step.step, s.step.action)
    if not last:
        return ["Nothing is ruled out yet: this is the first step."]
    lines = []
    if task is Task.TROUBLESHOOTING:
        ruled = [f"{_the(k, task)} (step {n}: {'inspecting' if a.startswith(INSPECT) else 'replacing'} "
                 f"{'them' if '-' in k else 'it'} did not help)" for k, (ans, n, a) in last.items() if ans == "n"]
        if ruled:
            lines.append(f"Ruled out by your answers: {_and(ruled)}.")
    else:
        made = [f"{_the(k, task)} (step {n})" for k, (ans, n, _) in last.items() if ans in ("y", "d")]
        not_made = [f"{_the(k, task)} (step {n})" for k, (ans, n, _) in last.items() if ans == "n"]
        if made:
            lines.append(f"Connected so far: {_and(made)}.")
        if not_made:
            lines.append(f"Did not connect (ruled out): {_and(not_made)}.")
    wasted = [f"step {n}" for _, (ans, n, _) in last.items() if ans == AUTO]
    if wasted:
        lines.append(f"Not asked ({_and(wasted)}): the planner repeated a step, which counted as a wasted step.")
    aside = [(k, n) for k, (ans, n, _) in last.items() if ans == "s"]
    for_now = [f"{_the(k, task)} (step {n})" for k, n in aside if k in session.deferred]
    twice = [f"{_the(k, task)} (step {n})" for k, n in aside if k in session.set_aside]
    if for_now:
        lines.append(f"Skipped for now: {_and(for_now)} — not ruled out; offered again once nothing more likely is left.")
    if twice:
        lines.append(f"Skipped twice: {_and(twice)} — not ruled out, but not offered again.")
    if not lines:
        lines.append("Nothing is ruled out yet.")
    return lines


def suggested(session: SessionView, call: LLMCall) -> tuple[str, Action | None]:
    """The LLM's suggestion in plain words, quoted (``"Replace the Backplate"``), or as it named it;
    and as an action (None when it named none the object has)."""
    parsed = parse_answer(call.raw, session.problem, set())
    if isinstance(parsed.action, Action):
        return f'"{plain_action(parsed.action).rstrip(".")}"', parsed.action
    named = re.fullmatch(r"\s*(\w+)\((.*)\)\s*", call.named or "")  # an action the object cannot take: Replace(Switch)
    if named:
        parts = tuple(p.strip() for p in named[2].split(",") if p.strip())
        return f'"{plain_action(Action(named[1], parts)).rstrip(".")}"', None
    return NO_STEP, None


def llm_reason(session: SessionView, call: LLMCall) -> str | None:
    """The LLM's reason as it gave it (stripped), or None."""
    if call.reasoning:
        return call.reasoning.strip() or None
    parsed = parse_answer(call.raw, session.problem, set())
    return parsed.reasoning.strip() if parsed.reasoning else None


def fitting_reason(session: SessionView, decision: Decision) -> str | None:
    """The LLM's reason, if it argues for the action shown: the LLM named that action, and its reason
    (to its last whole sentence) names the action's parts and no other."""
    action = decision.action
    info = decision.info
    if not isinstance(action, Action) or not isinstance(info, LLMLog | HybridLog):
        return None
    for call in [info.llm, *info.samples]:
        if call.parsed_action != str(action):
            continue
        text = whole_sentences(llm_reason(session, call) or "")
        if text and names_action(text, session.obj, action):
            return text
    return None


def who(session: SessionView, decision: Decision) -> str:
    """Who chose the step, and why, in words made from the causal model (the step view's "Why:")."""
    info = decision.info
    attr = decision.action.attribute
    because = model_words(session.obj, session.task, session.hcm, attr) if attr is not None else ""
    thing = "cause" if session.task is Task.TROUBLESHOOTING else "connection"
    if offered_again(info):
        return "You skipped this step earlier; nothing more likely is left, so it is offered again."
    if isinstance(info, HybridLog):
        words, _ = suggested(session, info.llm)
        if info.case == 3:
            return f"The LLM suggested it, and the causal model agrees: {because}."
        if info.case == 2:
            if info.llm.parsed_action == str(decision.action):
                return f"The LLM suggested it; the causal model had not named it, but now rates it most likely: {because}."
            return (f"The LLM suggested {words}; the causal model weighed that in and still rates this step "
                    f"the most likely: {because}.")
        what = "was tried already" if info.llm.failure == "repeat" else "was not a step it can take"
        if words == NO_STEP:
            return f"The LLM's answer named no step it can take, so the causal model chose this step: {because}."
        return f"The LLM's suggestion ({words}) {what}, so the causal model chose this step: {because}."
    if isinstance(info, LLMLog):
        if info.llm.parsed_action == str(decision.action):
            return "The LLM suggested it."
        words, _ = suggested(session, info.llm)
        what = "which was tried already" if info.llm.failure == "repeat" else "which is not a step it can take"
        said = "The LLM's answer named no step it can take" if words == NO_STEP else f"The LLM suggested {words}, {what}"
        if info.final_action == str(decision.action):  # selection hcm: no valid new answer, greedy on B
            return f"{said}; the causal model chose this step: {because}."
        return f"{said}. Nothing is done on your behalf: instead, the causal model's most likely untried step: {because}."
    if isinstance(info, GreedyLog):
        return f"The causal model rates it the most likely {thing} left: {because}."
    if isinstance(info, POMCPLog):
        if info.random:
            return "A look-ahead search (POMCP) found nothing to go on and picked an untried step at random."
        return f"A look-ahead search over the causal model (POMCP) expects this step to pay off soonest: {because}."
    if session.row.planner == "random":
        return "Chosen at random among the steps not tried yet."
    return f"The {session.row.planner} planner chose it."


def _tried_at(session: SessionView, action: Action) -> int | None:
    for s in session.steps:
        if s.step.action == str(action) and s.answer != "s":
            return s.step.step
    return None


def _llm_lines(session: SessionView, decision: Decision, share: dict[str, int]) -> list[str]:
    """What the LLM suggested, and why it was or was not followed."""
    info = decision.info
    if not isinstance(info, LLMLog | HybridLog):
        return []
    call = info.llm
    words, action = suggested(session, call)
    here = str(decision.action)
    followed = call.parsed_action == here
    unit = "share" if session.task is Task.TROUBLESHOOTING else "chance"
    lines = []
    if followed:
        if isinstance(info, HybridLog) and info.case == 2:
            lines.append(f"The LLM suggested this step. The causal model does not name it, but the LLM's suggestion "
                         f"raised it to the top ({share.get(decision.action.attribute.label, 0)} %), so it is followed."
                         if decision.action.attribute is not None else "The LLM suggested this step.")
        elif isinstance(info, HybridLog):
            lines.append("The LLM suggested this step too, and the causal model names it: it is followed.")
        else:
            lines.append("The LLM suggested this step; this planner follows the LLM as it is (no causal model weighs it).")
    elif action is not None and call.failure == FailureClass.REPEAT:
        at = _tried_at(session, action)
        when = f" at step {at}" if at is not None else ""
        lines.append(f"The LLM suggested {words}, which you tried{when} already, so it was not followed: nothing is "
                     "done on your behalf, and the most likely cause left is suggested instead.")
    elif action is not None and isinstance(info, HybridLog) and action.attribute is not None:
        label = action.attribute.label
        named = action.attribute in session.hcm.attributes
        if label in share and decision.action.attribute is not None:
            mine = share.get(decision.action.attribute.label, 0)
            why = ("the causal model names it too, but this step is as likely or more" if named
                   else f"the causal model does not name {_the(label, session.task)}")
            lines.append(f"The LLM suggested {words}. It was not followed: {why}; the suggestion raised its {unit} to "
                         f"{share[label]} %, still below this step's {mine} %." if not named else
                         f"The LLM suggested {words}. It was not followed: {why} ({share[label]} % against {mine} %).")
        else:
            lines.append(f"The LLM suggested {words}; the causal model rates this step more likely, so it was not followed.")
    else:
        failure = FAILURE_WORDS.get(FailureClass(call.failure), "it could not be used") if call.failure in set(
            FailureClass) else "it could not be used"
        lines.append(f"The LLM's answer ({words}) could not be followed: {failure.format(object=session.obj.display_name)}; "
                     "the most likely cause left is suggested instead.")
    reason = whole_sentences(llm_reason(session, call) or "")
    if reason:
        lines.append(f"The LLM's reason for {'it' if followed else 'its suggestion'}: \"{reason}\"")
    return lines


def tie_reason(session: SessionView, decision: Decision) -> str:
    """Why this step comes first among causes as likely as it: who or what broke the tie."""
    info = decision.info
    followed = isinstance(info, LLMLog | HybridLog) and info.llm.parsed_action == str(decision.action)
    if followed:
        return "the LLM suggested it"
    replaced = isinstance(info, LLMLog) and info.final_action != str(decision.action)
    rule = str(session.row.planner_settings.get("tie_break", "first" if replaced else ""))
    word = "causes" if session.task is Task.TROUBLESHOOTING else "connections"
    if isinstance(info, POMCPLog):
        return "a look-ahead search expects it to pay off soonest" if not info.random else "it was picked at random"
    if isinstance(info, GreedyLog | HybridLog) or replaced:
        if rule == "random":
            return f"the planner picks one of equally likely {word} at random (from the session's seed)"
        if rule == "last":
            return f"it comes last in the object file's order, and the planner takes the last of equally likely {word}"
        return "it comes first in the object file's order"
    if session.row.planner == "random":
        return "the planner picks at random"
    return f"the {session.row.planner} planner chose it"


def tie_line(session: SessionView, decision: Decision) -> str | None:
    """``Equally likely: the Lightbulb, the Cord … (26 % each); this one comes first because …`` when
    other causes are as likely as the step's (None otherwise)."""
    attr = decision.action.attribute
    if attr is None or offered_again(decision.info):
        return None
    chances = dict(session.chances())
    if attr.label not in chances:
        return None
    mine = chances[attr.label]
    skipped = session.skip_marks()  # not the planner's to choose from now
    others = [k for k, v in chances.items() if k != attr.label and tied(v, mine) and k not in skipped]
    if not others:
        return None
    share = dict(shares(session.task, list(chances.items()), attr.label))
    word = "causes" if session.task is Task.TROUBLESHOOTING else "connections"
    if len(others) > 3:  # a long tie: how many, not every name
        names = f"{_the(attr.label, session.task)} and {len(others)} other {word}"
    else:
        names = _and([_the(k, session.task) for k in [attr.label, *others]])
    return (f"Equally likely {word}: {names} ({share[attr.label]} % each); this one comes first because "
            f"{tie_reason(session, decision)}.")


def why_lines(session: SessionView, decision: Decision | None, *, repeat: bool = True) -> list[str]:
    """The plain answer to "why this step?" (see the module's docstring). ``repeat=False``: without what
    the step's view shows already beside it (the web page's "Why:" line and bars)."""
    if decision is None:
        return []
    attr = decision.action.attribute
    lines = [f"Why: {who(session, decision)}"] if repeat else []
    if attr is not None:
        does = _what_it_does(session, attr)
        if does:
            lines.append(does)
        lines.append(_chain(session, attr))
    lines += _answers(session)
    share = dict(shares(session.task, session.chances(), attr.label if attr is not None else None))
    lines += _llm_lines(session, decision, share)
    tie = tie_line(session, decision) if repeat else None
    if tie:
        lines.append(tie)
    likely = likely_line(session.task, session.chances(), first=attr.label if attr is not None else None,
                         marks=session.skip_marks()) if repeat else None
    if likely:
        lines.append(likely)
    return lines
