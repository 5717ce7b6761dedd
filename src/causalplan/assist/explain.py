"""What a session says about a step: who chose it and why, in plain words by default (who chose it,
the LLM's reason only when it argues for the action shown, words made from the causal model, why this
one of equally likely causes; :mod:`causalplan.assist.why` for the longer "why"), and in the paper's
terms (case, belief, the raw answer) on request (``--explain``, ``m`` after a "why", the web page's
details)."""

from __future__ import annotations

from typing import TYPE_CHECKING

from causalplan.assist.record import AUTO, SOLVED, UNSOLVED
from causalplan.assist.why import fitting_reason, llm_reason, suggested, tie_line, who
from causalplan.assist.words import KEYS, likely_line, plain_action, plain_label
from causalplan.objects import Task
from causalplan.planners.base import Decision
from causalplan.planners.record import GreedyLog, HybridLog, LLMLog, POMCPLog, Step, llm_calls
from causalplan.pomdp.actions import Action
from causalplan.pomdp.reward import StepKind

if TYPE_CHECKING:
    from causalplan.assist.session_view import SessionView

#: How the history shows each answer.
ANSWER_WORDS = {"y": "worked", "n": "did not work", "s": "skipped", "d": "done", AUTO: "wasted (not asked)"}


def reason_lines(session: SessionView, decision: Decision | None, *, explain: bool = False,
                 likely: bool = True) -> list[str]:
    """Why ``decision`` is suggested: who chose it and why, the LLM's reason when it fits the action,
    the causes tied with it and why it comes first, the most likely causes (unless ``likely=False``: the web
    page draws them); ``explain``: the
    paper's terms instead (:func:`technical_lines`)."""
    if decision is None:
        return []
    if explain:
        return technical_lines(session, decision, belief=likely)
    lines = [f"Why: {who(session, decision)}"]
    fits = fitting_reason(session, decision)
    if fits:
        lines.append(f'The LLM\'s reason: "{fits}"')
    tie = tie_line(session, decision)
    if tie:
        lines.append(tie)
    attr = decision.action.attribute
    chances = likely_line(session.task, session.chances(), first=attr.label if attr is not None else None,
                          marks=session.skip_marks()) if likely else None
    if chances:
        lines.append(chances)
    return lines


def technical_lines(session: SessionView, decision: Decision, *, belief: bool = True) -> list[str]:
    """The step in the paper's terms: the hybrid's case and belief update, greedy's belief, POMCP's
    value, each LLM reason as given, and the belief of the top attributes."""
    info = decision.info
    lines: list[str] = []
    if isinstance(info, HybridLog):
        words, _ = suggested(session, info.llm)
        if info.case == 3:
            lines.append(f"The LLM suggested {words}, and the causal model agrees (case 3).")
        elif info.case == 2 and info.update is not None:
            u = info.update
            lines.append(f"The LLM suggested {words}, which the causal model does not mark (case 2): its belief "
                         f"rose from {u.before:.2f} to {u.after:.2f}, and the attribute of highest belief is suggested.")
        else:
            what = (f"suggested {words}, which was tried already" if info.llm.failure == "repeat"
                    else f"gave no usable action ({str(info.llm.failure).replace('-', ' ')})")
            lines.append(f"The LLM {what} (case 1): the attribute of highest belief is suggested.")
    elif isinstance(info, LLMLog):
        lines.append(f"The LLM suggested {suggested(session, info.llm)[0]} ({info.llm.failure}); executed: "
                     f"{decision.action}.")
    elif isinstance(info, GreedyLog):
        lines.append(f"It has the highest belief left ({info.belief:.2f}).")
    elif isinstance(info, POMCPLog):
        if info.random:
            lines.append("POMCP ran out of particles: an untried action, uniformly.")
        else:
            value = f"{info.value:.2f}" if info.value is not None else "?"
            lines.append(f"POMCP's best action: value {value} after {info.visits} visits ({info.particles} particles).")
    else:
        lines.append(who(session, decision))
    for call in llm_calls(info):
        why = llm_reason(session, call)
        if why:
            lines.append(f"The LLM's reason (for {call.parsed_action}): {why}")
    top = session.top_belief() if belief else []
    if top:
        lines.append("Belief: " + ", ".join(f"{k} {v:.2f}" for k, v in top))
    return lines


def explain_lines(session: SessionView, decision: Decision | None) -> list[str]:
    """The longer explanation (``why``): the step in the paper's terms, the whole belief, the LLM's raw answer."""
    lines = technical_lines(session, decision) if decision is not None else []
    belief = session.belief
    if belief is not None:
        if session.task is Task.TROUBLESHOOTING:
            lines.append("The whole belief B (the paper's: each untried attribute's own value — α for one the causal "
                         "model marks, 1 − α otherwise, then updated — not a chance: they need not add up to 1; the "
                         "percentages of the most likely causes are these values scaled to add up to 100):")
        else:
            lines.append("The whole belief B (the paper's: each untried connection's own probability of being one "
                         "of the object's connections; the percentages shown are these values):")
        lines += [f"  {k:<40} {v:.3f}" for k, v in sorted(belief.as_dict().items(), key=lambda kv: -kv[1])]
    if decision is not None:
        for call in llm_calls(decision.info):
            lines.append(f"The LLM's answer, as it came ({call.failure}, {call.prompt_tokens} prompt + "
                         f"{call.completion_tokens} completion tokens{', cached' if call.cache_hit else ''}):")
            lines.append("  " + (call.raw.strip() or "(empty)"))
        lines.append(f"Action: {decision.action}")
    skipped = still_skipped(session)
    if skipped:
        lines.append("Skipped (not done yet): " + ", ".join(skipped))
    return lines


def still_skipped(session: SessionView) -> list[str]:
    """The labels skipped and not answered since (in the order they were skipped)."""
    last: dict[str, str] = {}
    for s in session.steps:
        if s.step.attribute is not None:
            last[s.step.attribute] = s.answer
    return [label for label in dict.fromkeys(session.skipped) if last.get(label) == "s"]


def _steps_words(n: int) -> str:
    return f"{n} step{'s' * (n != 1)}"


def summary(session: SessionView, *, explain: bool = False) -> str:
    """``Solved in 3 steps: the fault was the Cord.`` (what was skipped or left, too); ``explain``
    adds the paper's reward."""
    n = session.n_answered
    skips = sum(1 for s in session.steps if s.answer == "s")
    steps = _steps_words(n) + (f" (and {skips} skip{'s' * (skips != 1)})" if skips else "")
    skipped = still_skipped(session)
    if session.status == SOLVED:
        if session.task is Task.TROUBLESHOOTING:
            head = f"Solved in {steps}: the fault was the {plain_label(session.found[-1], session.task)}."
        else:
            head = f"Assembled in {steps}."
            left = session.expected_left()
            if left and session.steps and session.steps[-1].answer == "d":
                head += (" You said it was complete; the causal model expected more, not made: "
                         + ", ".join(plain_label(k, session.task) for k in left) + ".")
    elif session.status == UNSOLVED:
        head = f"Not solved: nothing left to suggest after {steps}."
    else:
        head = f"Ongoing: {steps} so far."
    if skipped:
        head += " Skipped: " + " ".join(plain_action(session.problem.action_for(session.obj.parse_attribute(k)))
                                        for k in skipped)
    if explain:
        record = session.record()
        head += f" Reward {record.reward} / {record.max_reward} ({record.reward_pct:.1f} %)."
    return head


def history(session: SessionView) -> list[tuple[int, str, str, int]]:
    """Each stored step: its number, the action in plain words, the answer in words, its reward."""
    out = []
    for s in session.steps:
        action = plain_action(_action(session, s.step))
        out.append((s.step.step, action, ANSWER_WORDS.get(s.answer, KEYS.get(s.answer, s.answer)), s.step.reward))
    return out


def _action(session: SessionView, step: Step) -> Action | str:
    if step.attribute is None or step.kind == StepKind.INVALID:
        return step.action
    return session.problem.action_for(session.obj.parse_attribute(step.attribute))
