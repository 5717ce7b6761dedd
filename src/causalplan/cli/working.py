"""A live working line on the terminal while something slow runs (loading the planner and its model,
planning a step): ``… planning step 2 (asking the LLM) 3.4 s``, redrawn in place and wiped when done.

Only on a terminal: piped output stays the clean transcript. The first frame is drawn at once, so
the line is there from the first moment, whatever the planner does next.

The command line's entry point (:mod:`causalplan.cli.entry`) draws ``causalplan assist``'s line before it
imports the rest of the command line (typer, the planners, numpy…), with :func:`start_early`; the assist
command takes that same line over (:func:`take_early`), so it keeps ticking, with no second line. This
module imports nothing of causalplan and nothing slow.
"""

from __future__ import annotations

import sys
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from typing import TextIO

FRAMES = "⠋⠙⠹⠸⠼⠴⠦⠧⠇⠏"
#: Seconds between redraws.
INTERVAL = 0.2


class Working:
    """The working line: :meth:`start` draws it (and keeps redrawing it with the time elapsed),
    :meth:`stop` wipes it. ``what`` may change while it runs (:meth:`show`)."""

    def __init__(self, stream: TextIO | None = None):
        self.stream = stream if stream is not None else sys.stdout
        self.enabled = bool(getattr(self.stream, "isatty", lambda: False)())
        self.what = ""
        self._since = time.monotonic()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._lock = threading.Lock()
        self._frame = 0

    def show(self, what: str) -> None:
        """Say what is being done now (the clock starts again) and start the line if it is not running.
        The same ``what`` again while the line runs changes nothing (its clock goes on)."""
        if self._thread is not None and what == self.what:
            return
        with self._lock:
            self.what = what
            self._since = time.monotonic()
        if self._thread is None:
            self.start()
        else:
            self._draw()

    def start(self) -> None:
        if not self.enabled or self._thread is not None:
            return
        self._stop.clear()
        self._draw()
        self._thread = threading.Thread(target=self._run, name="causalplan-working", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        thread, self._thread = self._thread, None
        if thread is None:
            return
        self._stop.set()
        if thread.ident is not None:  # a Ctrl-C can land between making the thread and its start
            thread.join(2)
        with self._lock:
            self.stream.write("\r\x1b[K")
            self.stream.flush()

    def _run(self) -> None:
        while not self._stop.wait(INTERVAL):
            self._draw()

    def _draw(self) -> None:
        with self._lock:
            if self._stop.is_set() and self._thread is None:
                return
            elapsed = time.monotonic() - self._since
            frame = FRAMES[self._frame % len(FRAMES)]
            self._frame += 1
            try:
                self.stream.write(f"\r\x1b[K{frame} {self.what} … {elapsed:.1f} s")
                self.stream.flush()
            except (OSError, ValueError):  # the terminal went away
                self._stop.set()

    @contextmanager
    def doing(self, what: str) -> Iterator[None]:
        """The line shows ``what`` while the block runs, and is wiped after it."""
        self.show(what)
        try:
            yield
        finally:
            self.stop()


#: The line :func:`start_early` drew, until a command takes it over (or it is wiped).
_early: Working | None = None


def start_early(what: str) -> Working:
    """Draw the working line now (on a terminal), for the command that is still being imported to take over."""
    global _early
    wipe_early()
    _early = Working()
    _early.show(what)
    return _early


def take_early() -> Working | None:
    """The line :func:`start_early` drew (None if none): the caller keeps it going and stops it."""
    global _early
    working, _early = _early, None
    return working


def wipe_early() -> None:
    """Wipe the early line if no command took it over (before an error message, at exit)."""
    working = take_early()
    if working is not None:
        working.stop()


__all__ = ["Working", "start_early", "take_early", "wipe_early"]
