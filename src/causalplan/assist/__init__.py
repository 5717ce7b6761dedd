"""The assistant: a planner helping a person troubleshoot or assemble a real object, step by step
(``causalplan assist`` in the terminal, ``causalplan serve`` in the browser).

Sessions live in a results store (:mod:`causalplan.assist.store`); the rules of a session — what the
answers mean, the rewards, undo and skip — are in :mod:`causalplan.assist.session`.

The public names are loaded when first used (PEP 562), as the package's own: importing a light module
of the assistant (``causalplan.assist.serving``, whose limits the command line's options show) does not
import the sessions, the planners and numpy first.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from causalplan.assist.loading import assist_problem
    from causalplan.assist.record import session_record, session_rows
    from causalplan.assist.session import AssistSession
    from causalplan.assist.start import create_session
    from causalplan.assist.store import AssistError, AssistStore, SessionChanged
    from causalplan.assist.words import parse_key, plain_action

#: Each public name and the module it is loaded from.
_PUBLIC: dict[str, str] = {
    "assist_problem": "causalplan.assist.loading",
    "session_record": "causalplan.assist.record",
    "session_rows": "causalplan.assist.record",
    "AssistSession": "causalplan.assist.session",
    "create_session": "causalplan.assist.start",
    **dict.fromkeys(["AssistError", "AssistStore", "SessionChanged"], "causalplan.assist.store"),
    **dict.fromkeys(["parse_key", "plain_action"], "causalplan.assist.words"),
}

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


def __getattr__(name: str) -> Any:
    """A public name, imported from its module on first use (and kept)."""
    module = _PUBLIC.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *__all__})
