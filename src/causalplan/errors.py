"""Every error causalplan raises on purpose derives from :class:`CausalplanError`.

Messages say what was wrong, where (file and entry), and what to do; the CLI prints
them on one line and exits with status 2.
"""

from __future__ import annotations

import difflib
import re
from collections.abc import Collection, Iterable, Mapping


def one_line(message: object) -> str:
    """A message on one line (line breaks and the indentation after them become one space)."""
    return re.sub(r"\s*[\r\n]+\s*", " ", str(message)).strip()


class CausalplanError(Exception):
    """Root of the errors causalplan raises for bad input or a failed backend."""


class ObjectFileError(CausalplanError):
    """An object file (YAML) or a causal-model file is malformed."""


class UnknownObjectError(CausalplanError):
    """An object name that is neither in the catalogue nor an existing file."""


class UnknownPartError(CausalplanError):
    """A part name that the object does not have (after aliases and case)."""


class UnknownPlannerError(CausalplanError):
    """A planner name that is not registered."""


class FaultError(CausalplanError):
    """A fault that is not in the object's fault list."""


class ConfigError(CausalplanError):
    """An experiment or planner configuration that cannot be used."""


class BackendError(CausalplanError):
    """An LLM backend failed in a way a retry will not fix (wrong key, unknown model...)."""


class TransientBackendError(CausalplanError):
    """A backend failure that a retry may fix (rate limit, server error, timeout, lost connection,
    a malformed or empty answer). ``retry_after_s``: how long the server asked us to wait
    (its ``Retry-After`` header), if it said. ``rate_limited``: the server refused the request
    for its rate limit (HTTP 429): the endpoint's limiter slows every request to it, not only this one."""

    def __init__(self, message: str, *, retry_after_s: float | None = None, rate_limited: bool = False):
        super().__init__(message)
        self.retry_after_s = retry_after_s
        self.rate_limited = rate_limited


class BudgetExhausted(CausalplanError):
    """The next LLM request would pass the run's budget (``--max-cost``, ``--max-tokens``, ``--max-calls``):
    none is sent. Requests already in flight finish and are kept; the run stops (exit status
    :data:`BUDGET_EXIT_STATUS`) and a rerun with a larger budget resumes."""


#: The exit status of a run stopped by its budget (not 0, 1 or 2: nothing failed, nothing was wrong with the input).
BUDGET_EXIT_STATUS = 3


class StepTimeoutError(BackendError):
    """One step's LLM call took longer than ``step_timeout_s`` across all its attempts: the run stops."""


def plural(n: int, word: str, many: str | None = None) -> str:
    """``1 step``, ``2 steps`` (``many``: the plural when it is not ``word + "s"``)."""
    return f"{n} {word if n == 1 else many or word + 's'}"


def did_you_mean(value: object, choices: Iterable[object], spellings: Mapping[str, str] | None = None) -> str:
    """`` (did you mean 'greedy'?)`` for the choice closest to a mistyped ``value`` (difflib's ratio ≥ 0.75,
    case ignored), or ``""`` when none is close: what every "unknown NAME" message adds.

    ``spellings``: other names of a choice (an alias, a display name: ``wall lamp`` → ``wall_lamp``), which
    are matched like the names. Failing a close match, a ``value`` of 3 letters or more that is a whole
    word of a name or spelling (``lamp``), or 4 or more inside one (``Bulb`` in ``Lightbulb``), suggests
    the choices it names — those of the fewest words, at most three (``'wall_lamp', 'desk_lamp' or
    'kerosene_lamp'``)."""
    names = {str(c).lower(): str(c) for c in choices}
    for other, choice in (spellings or {}).items():
        names.setdefault(other.lower(), choice)
    text = str(value).lower()[:200]
    close = difflib.get_close_matches(text, list(names), n=1, cutoff=0.75)
    if close:
        return f" (did you mean {names[close[0]]!r}?)"
    typed = _words(text)
    if len(typed) != 1 or len(typed[0]) < 3:
        return ""
    word = typed[0]
    found: dict[str, int] = {}
    for name, choice in names.items():
        parts = _words(name)
        if word in parts or (len(word) >= 4 and any(word in part for part in parts)):
            found[choice] = min(found.get(choice, len(parts)), len(parts))
    if not found:
        return ""
    fewest = min(found.values())
    best = [c for c, n in found.items() if n == fewest][:3]
    listed = " or ".join(repr(c) for c in best) if len(best) < 3 else f"{best[0]!r}, {best[1]!r} or {best[2]!r}"
    return f" (did you mean {listed}?)"


def _words(text: str) -> list[str]:
    """The words of a name: ``Lamp_body-Cord`` → ``lamp``, ``body``, ``cord``."""
    return [w for w in re.split(r"[\s_\-–,|+]+", text.lower()) if w]


def check_choice(what: str, value: object, choices: Collection[str]) -> None:
    """Raise :class:`ConfigError` unless ``value`` is one of ``choices`` (names the option and the choices)."""
    if value not in choices:
        raise ConfigError(f"unknown {what} {value!r}{did_you_mean(value, choices)}; use one of {', '.join(map(str, choices))}")
