"""The working line is wiped cleanly even when a Ctrl-C landed while its thread was being started."""

from __future__ import annotations

import io
import threading

from causalplan.cli.working import Working


class _Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_stop_after_an_interrupted_start_wipes_the_line() -> None:
    # what start() leaves when KeyboardInterrupt arrives inside Thread.start(): a thread made, never started
    working = Working(_Terminal())
    working._thread = threading.Thread(target=lambda: None)
    working.stop()  # once: RuntimeError "cannot join thread before it is started", a traceback after the Ctrl-C
    assert working.stream.getvalue().endswith("\r\x1b[K")
