"""The ``causalplan`` command's entry point (the console script and ``python -m causalplan``).

``causalplan assist`` on a terminal shows its working line from the first moment: :func:`main` draws the
line's first frame *before* it imports the command line (typer, rich, the command modules and, through
them, numpy, the objects, the planners, SQLAlchemy — seconds on a busy machine), and the assist command
takes that same line over (:func:`causalplan.cli.working.take_early`). Every other command, and assist
with ``--help`` or ``--list`` or with its output piped, goes straight to the typer app as before.

``CAUSALPLAN_FIRST_FRAME_MODULES=FILE`` writes the names of the modules imported when the first frame was
drawn into FILE, one a line (the terminal test checks that none of the slow ones is among them).
"""

from __future__ import annotations

import os
import sys


def early_line(args: list[str]) -> str | None:
    """What ``causalplan assist``'s working line first says for these arguments, or None when no line
    is drawn early (another command, ``--help``, ``--list``)."""
    if not args or args[0] != "assist":
        return None
    rest = args[1:]
    if any(a in ("--help", "--list") for a in rest):
        return None
    for k, a in enumerate(rest):
        if a.startswith("--resume"):
            value = a.partition("=")[2] if "=" in a else (rest[k + 1] if k + 1 < len(rest) else "")
            return f"loading session {value.strip()}"
    return "starting the session"


def main(argv: list[str] | None = None) -> None:
    """Run ``causalplan`` with ``argv`` (default: the command line), exiting with the command's status."""
    args = sys.argv[1:] if argv is None else argv
    what = early_line(args) if sys.stdout is not None and sys.stdout.isatty() else None
    try:
        if what is not None:
            from causalplan.cli.working import start_early

            start_early(what)
            trace = os.environ.get("CAUSALPLAN_FIRST_FRAME_MODULES")
            if trace:
                with open(trace, "w", encoding="utf-8") as f:
                    f.write("\n".join(sorted(sys.modules)) + "\n")
        from causalplan.cli import app
    except KeyboardInterrupt:  # Ctrl-C while the command line is being imported: one line, no traceback
        _wipe(what)
        print("interrupted", file=sys.stderr)
        sys.exit(130)
    try:
        app(args=args)
    finally:
        _wipe(what)


def _wipe(what: str | None) -> None:
    if what is not None:
        from causalplan.cli.working import wipe_early

        wipe_early()


__all__ = ["early_line", "main"]
