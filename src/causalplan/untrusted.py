"""Text from outside causalplan — a server's answer or error message, a value read back from a store or a
file — made safe to keep and to show.

- :func:`valid_text`: valid Unicode, which UTF-8 can encode. JSON's ``"\\ud800"`` decodes to a lone
  surrogate, which no encoder takes: printing it, writing it to a file or to SQLite fails. Each lone
  surrogate becomes U+FFFD (the replacement character); a surrogate pair JSON escapes (``"\\ud83d\\ude00"``)
  is already one character when decoded and stays. Applied where the text comes in (an HTTP answer), so
  what is cached, stored, reported and printed is valid.
- :func:`printable`: what a terminal is shown of it. A terminal obeys what the text says: ESC starts the
  sequences that clear the screen, move the cursor or set the window's title (``ESC[2J``, ``ESC]0;…BEL``),
  BEL rings, CR and BS write over the line, U+202E shows what follows reversed. Every C0 and C1 control
  character, DEL, the bidirectional controls, the line and paragraph separators and lone surrogates are
  written as escapes instead (``\\x1b``, ``\\u202e``), so the line reads as it is stored. ``lines=True``
  keeps line feeds and tabs (a multi-line answer shown as one).

Every untrusted string causalplan prints goes through :func:`printable` — error lines, log lines (the
log filter of :mod:`causalplan.redact`), ``run``'s step trace, the runner's and ``status``'s lines;
text causalplan writes itself needs none.
"""

from __future__ import annotations

import re

from causalplan.limits import BIDI_CONTROLS

_SURROGATE = re.compile("[\ud800-\udfff]")
#: Besides the C0 controls: DEL and the C1 controls, the line and paragraph separators, the bidi controls,
#: lone surrogates.
_OTHERS = "\x7f-\x9f\u2028\u2029\ud800-\udfff" + "".join(sorted(BIDI_CONTROLS))
_ESCAPED = re.compile(f"[\x00-\x1f{_OTHERS}]")
_ESCAPED_LINES = re.compile(f"[\x00-\x08\x0b-\x1f{_OTHERS}]")  # tab (0x09) and line feed (0x0a) kept


def valid_text(text: str) -> str:
    """``text`` with each lone surrogate replaced by U+FFFD (the same string when there is none)."""
    return _SURROGATE.sub("\ufffd", text) if _SURROGATE.search(text) else text


_SHORT = {"\t": "\\t", "\n": "\\n", "\r": "\\r"}


def _escape(match: re.Match[str]) -> str:
    char = match.group()
    if char in _SHORT:
        return _SHORT[char]
    code = ord(char)
    return f"\\x{code:02x}" if code < 0x100 else f"\\u{code:04x}"


def printable(text: object, *, lines: bool = False) -> str:
    """``text`` as a terminal should show it: control, bidi and separator characters and lone surrogates
    written as escapes (``\\x1b``, ``\\u202e``); ``lines``: line feeds and tabs kept."""
    s = str(text)
    pattern = _ESCAPED_LINES if lines else _ESCAPED
    return pattern.sub(_escape, s) if pattern.search(s) else s
