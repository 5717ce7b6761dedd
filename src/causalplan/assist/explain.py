"""What a session says about a step: who chose it and why, in plain words by default (who chose it,
the LLM's reason only when it argues for the action shown, words made from the causal model), and in
the paper's terms (case, belief, the raw answer) on request (``--explain``, the web page's details)."""

from __future__ import annotations

from typing import TYPE_CHECKING, Protocol

from causalplan.assist.record import AUTO, SOLVED, UNSOLVED, offered_again
from causalplan.assist.words import KEYS, likely_line, model_words, names_action, plain_action, plain_label, whole_sentences
from causalplan.llm.parsing import parse_answer
from causalplan.objects import Task
from causalplan.planners.base import Decision
from causalplan.planners.record import GreedyLog, HybridLog, LLMCall, LLMLog, POMCPLog, Step, llm_calls
from causalplan.pomdp.actions import Action
from causalplan.pomdp.reward import StepKind

if TYPE_CHECKING:
    from causalplan.assist.store import SessionRow, StoredStep
    from causalplan.objects import CausalModel, ObjectModel
    from causalplan.planners.record import EpisodeRecord
    from causalplan.pomdp.belief import FactoredBelief
    from causalplan.pomdp.problem import Problem


class SessionView(Protocol):
    """What the words read of a session (an :class:`~causalplan.assist.session.AssistSession`): named here,
    so this module needs nothing of the session's and the session imports it alone."""

    row: SessionRow
    obj: ObjectModel
    task: Task
    hcm: CausalModel
    problem: Problem
    found: list[str]
    skipped: list[str]
    steps: list[StoredStep]
    n_answered: int

    @property
    def status(self) -> str: ...
    @property
    def belief(self) -> FactoredBelief | None: ...
    def chances(self) -> list[tuple[str, float]]: ...
    def top_belief(self, n: int = ...) -> list[tuple[str, float]]: ...
    def expected_left(self) -> list[str]: ...
    def record(self) -> EpisodeRecord: ...

#: How the history shows each answer.
ANSWER_WORDS = {"y": "worked", "n": "did not work", "s": "skipped", "d": "done", AUTO: "wasted (not asked)"}


def _suggested(session: SessionView, call: LLMCall) -> str:
    """The LLM's suggestion in plain words, quoted (``"Replace the Backplate"``), or as it named it."""
    parsed = parse_answer(call.raw, session.problem, set())
    if isinstance(parsed.action, Action):
        return f'"{plain_action(parsed.action).rstrip(".")}"'
    return call.named or call.parsed_action


def _llm_reason(session: SessionView, call: LLMCall) -> str | None:
    if call.reasoning:
        return call.reasoning.strip() or None
    parsed = parse_answer(call.raw, session.problem, set())
    return parsed.reasoning.strip() if parsed.reasoning else None


def _fitting_reason(session: SessionView, decision: Decision) -> str | None:
    """The LLM's reason, if it argues for the action shown: the LLM named that action, and its reason
    (to its last whole sentence) names the action's parts and no other."""
    action = decision.action
    info = decision.info
    if not isinstance(action, Action) or not isinstance(info, LLMLog | HybridLog):
        return None
    for call in [info.llm, *info.samples]:
        if call.parsed_action != str(action):
            continue
        text = whole_sentences(_llm_reason(session, call) or "")
        if text and names_action(text, session.obj, action):
            return text
    return None


def _who(session: SessionView, decision: Decision) -> str:
    """Who chose the step, and why, in words made from the causal model."""
    info = decision.info
    attr = decision.action.attribute
    because = model_words(session.obj, session.task, session.hcm, attr) if attr is not None else ""
    thing = "cause" if session.task is Task.TROUBLESHOOTING else "connection"
    if offered_again(info):
        return "You skipped this step earlier; nothing more likely is left, so it is offered again."
    if isinstance(info, HybridLog):
        suggested = _suggested(session, info.llm)
        if info.case == 3:
            return f"The LLM suggested it, and the causal model agrees: {because}."
        if info.case == 2:
            if info.llm.parsed_action == str(decision.action):
                return f"The LLM suggested it; the causal model had not named it, but now rates it most likely: {because}."
            return (f"The LLM suggested {suggested}; the causal model weighed that in and still rates this step "
                    f"the most likely: {because}.")
        what = "was tried already" if info.llm.failure == "repeat" else "was not a step it can take"
        return f"The LLM's suggestion ({suggested}) {what}, so the causal model chose this step: {because}."
    if isinstance(info, LLMLog):
        if info.llm.parsed_action == str(decision.action):
            return "The LLM suggested it."
        suggested = _suggested(session, info.llm)
        what = "which was tried already" if info.llm.failure == "repeat" else "which is not a step it can take"
        if info.final_action == str(decision.action):  # selection hcm: no valid new answer, greedy on B
            return f"The LLM suggested {suggested}, {what}; the causal model chose this step: {because}."
        return (f"The LLM suggested {suggested}, {what}. Nothing is done on your behalf: instead, the causal "
                f"model's most likely untried step: {because}.")
    if isinstance(info, GreedyLog):
        return f"The causal model rates it the most likely {thing} left: {because}."
    if isinstance(info, POMCPLog):
        if info.random:
            return "A look-ahead search (POMCP) found nothing to go on and picked an untried step at random."
        return f"A look-ahead search over the causal model (POMCP) expects this step to pay off soonest: {because}."
    if session.row.planner == "random":
        return "Chosen at random among the steps not tried yet."
    return f"The {session.row.planner} planner chose it."


def reason_lines(session: SessionView, decision: Decision | None, *, explain: bool = False,
                 likely: bool = True) -> list[str]:
    """Why ``decision`` is suggested: who chose it and why, the LLM's reason when it fits the action,
    the most likely causes (unless ``likely=False``: the web page draws them); ``explain``: the
    paper's terms instead (:func:`technical_lines`)."""
    if decision is None:
        return []
    if explain:
        return technical_lines(session, decision, belief=likely)
    lines = [f"Why: {_who(session, decision)}"]
    fits = _fitting_reason(session, decision)
    if fits:
        lines.append(f'The LLM\'s reason: "{fits}"')
    chances = likely_line(session.task, session.chances()) if likely else None
    if chances:
        lines.append(chances)
    return lines


def technical_lines(session: SessionView, decision: Decision, *, belief: bool = True) -> list[str]:
    """The step in the paper's terms: the hybrid's case and belief update, greedy's belief, POMCP's
    value, each LLM reason as given, and the belief of the top attributes."""
    info = decision.info
    lines: list[str] = []
    if isinstance(info, HybridLog):
        suggested = _suggested(session, info.llm)
        if info.case == 3:
            lines.append(f"The LLM suggested {suggested}, and the causal model agrees (case 3).")
        elif info.case == 2 and info.update is not None:
            u = info.update
            lines.append(f"The LLM suggested {suggested}, which the causal model does not mark (case 2): its belief "
                         f"rose from {u.before:.2f} to {u.after:.2f}, and the attribute of highest belief is suggested.")
        else:
            what = (f"suggested {suggested}, which was tried already" if info.llm.failure == "repeat"
                    else f"gave no usable action ({str(info.llm.failure).replace('-', ' ')})")
            lines.append(f"The LLM {what} (case 1): the attribute of highest belief is suggested.")
    elif isinstance(info, LLMLog):
        lines.append(f"The LLM suggested {_suggested(session, info.llm)} ({info.llm.failure}); executed: "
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
        lines.append(_who(session, decision))
    for call in llm_calls(info):
        why = _llm_reason(session, call)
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
        lines.append("The whole belief (the chance that each attribute is "
                     + ("the fault" if session.task is Task.TROUBLESHOOTING else "a true connection")
                     + "; for troubleshooting, exactly one is):")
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
