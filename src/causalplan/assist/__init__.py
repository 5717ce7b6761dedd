"""The assistant: a planner helping a person troubleshoot or assemble a real object, step by step
(``causalplan assist`` in the terminal, ``causalplan serve`` in the browser).

Sessions live in a results store (:mod:`causalplan.assist.store`); the rules of a session — what the
answers mean, the rewards, undo and skip — are in :mod:`causalplan.assist.session`.
"""

from causalplan.assist.loading import assist_problem
from causalplan.assist.record import session_record, session_rows
from causalplan.assist.session import AssistSession
from causalplan.assist.start import create_session
from causalplan.assist.store import AssistError, AssistStore, SessionChanged
from causalplan.assist.words import parse_key, plain_action

__all__ = [
    "AssistError",
    "AssistSession",
    "AssistStore",
    "SessionChanged",
    "assist_problem",
    "create_session",
    "parse_key",
    "plain_action",
    "session_record",
    "session_rows",
]
