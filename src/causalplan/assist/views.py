"""What the web app's session page shows: the step in plain words, the most likely causes as bars,
the details in the paper's terms, the history — computed under the session's lock."""

from __future__ import annotations

from typing import Any

from causalplan.assist.session import AssistSession
from causalplan.assist.words import percentages, plain_action, plain_label, question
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
    chances = sorted(session.chances(), key=lambda kv: -kv[1])[:BARS] if decision is not None else []
    if session.task is Task.TROUBLESHOOTING:  # the fault locations left, normalised: exactly one is the fault
        whole = dict(percentages(sorted(session.chances(), key=lambda kv: -kv[1])))
        shown = [(plain_label(k, session.task), whole[k]) for k, _ in chances]
    else:
        shown = [(plain_label(k, session.task), round(100 * v)) for k, v in chances]
    peak = max((v for _, v in shown), default=1) or 1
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
        "details": session.explain() if decision is not None else [],
        "bars": [(label, pct, 100.0 * pct / peak) for label, pct in shown],
        "history": session.history(),
        "summary": session.summary(),
        "summary_explained": session.summary(explain=True),
        "assembly": session.task is Task.ASSEMBLY,
        "can_undo": any(s.answer != "auto" for s in session.steps),
        "confirm": [plain_label(k, session.task) for k in left],
        "notice": notice,
        "store": store,
    }


