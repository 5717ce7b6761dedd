"""What the web app's session page shows: the step in plain words, the most likely causes as bars
(the terminal's numbers; a bar's width is its share of 100 %), the plain "why", the details in the
paper's terms, the history — computed under the session's lock — and what a working page keeps on
screen about the answer just given."""

from __future__ import annotations

from typing import Any

from causalplan.assist.session import AssistSession
from causalplan.assist.words import SET_ASIDE, aside_last, plain_action, plain_label, question, shares
from causalplan.objects import Task

#: How many causes (connections) the bars show.
BARS = 8

NOTICES = {"changed": "The session was changed elsewhere; this is how it is now.",
           "twice": "That answer was sent already; this is the step after it."}

def answered_twice(session: AssistSession, key: str, step_text: str) -> bool:
    """Whether an answer repeats the one already stored for the page's step (a double click, a form
    sent again after Back): the page showed step ``step_text`` and that step was answered ``key``."""
    if not step_text.isascii() or not step_text.isdigit() or key == "u":
        return False
    n = int(step_text)
    return 1 <= n <= len(session.steps) and session.steps[n - 1].answer == key and n < session.step_number


def session_view(session: AssistSession, store: str, notice: str | None = None, confirm: bool = False) -> dict[str, Any]:
    """What the session page shows (computed under the session's lock; the step is planned already)."""
    decision = session.suggest()
    bars: list[tuple[str, int, str]] = []
    if decision is not None:  # the numbers the terminal shows (words.shares), set-aside causes last and kept
        attr = decision.action.attribute
        marks = session.skip_marks()
        shown = aside_last(shares(session.task, session.chances(), attr.label if attr is not None else None), marks)
        kept = [kv for kv in shown if marks.get(kv[0]) != SET_ASIDE][:BARS]
        bars = [(plain_label(k, session.task), pct, marks.get(k, ""))
                for k, pct in kept + [kv for kv in shown if marks.get(kv[0]) == SET_ASIDE]]
    left = session.expected_left() if confirm and decision is not None else []
    return {
        "id": session.id,
        "object": session.obj.display_name,
        "object_name": session.obj.name,
        "task": str(session.task),
        "problem": session.obj.problem if session.task is Task.TROUBLESHOOTING else None,
        "planner": session.row.planner,
        "causal_model": session.hcm.name,
        "seed": session.row.seed,
        "status": session.status,
        "revision": session.revision,
        "step_number": session.step_number,
        "suggestion": plain_action(decision.action) if decision is not None else None,
        "action": str(decision.action) if decision is not None else None,
        "question": question(session.task),
        "reason": session.reason(likely=False) if decision is not None else [],
        "why": session.why(repeat=False) if decision is not None else [],
        "details": session.explain() if decision is not None else [],
        "bars": bars,  # (label, % — also the bar's width, of 100 —, "skipped for now" / "skipped twice" / "")
        "history": session.history(),
        "summary": session.summary(),
        "summary_explained": session.summary(explain=True),
        "assembly": session.task is Task.ASSEMBLY,
        "can_undo": any(s.answer != "auto" for s in session.steps),
        "confirm": [plain_label(k, session.task) for k in left],
        "notice": notice,
        "store": store,
    }




def answered_lines(session: AssistSession, key: str, skipped_again: bool = False) -> list[str]:
    """What the working page keeps on screen while the next step is planned: the step just answered
    and the answer (``Step 1: Replace the Lightbulb.`` / ``Your answer: did not work``), or the undo."""
    if key == "u":
        return ["You took back the last answer."]
    if not session.history():
        return []
    n, action, answer, _ = session.history()[-1]
    said = {"s": "skip — set aside, not offered again" if skipped_again else "skip — not now, offered again later"}
    return [f"Step {n}: {action}", f"Your answer: {said.get(key, answer)}"]
