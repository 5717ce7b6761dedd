"""`causalplan assist` in a real terminal (a pseudo-terminal driven by pexpect): the working line is
there from the first moment — before the command line's slow imports, before the session exists, before
the planner (and any model) is loaded, before the first step is planned — and is wiped before the step
is printed."""

from __future__ import annotations

import os
import re
import signal
import statistics
import sys
import time
from pathlib import Path

import pytest

pexpect = pytest.importorskip("pexpect", reason="pexpect is not installed (pip install 'causalplan[dev]')")

ANSWERS = Path(__file__).with_name("wall_lamp_answers.json")
SRC = Path(__file__).resolve().parents[2] / "src"


def _env(**extra: str) -> dict[str, str]:
    return {**os.environ, "PYTHONPATH": os.pathsep.join([str(SRC), os.environ.get("PYTHONPATH", "")]),
            "COLUMNS": "100", "LINES": "40", "TERM": "xterm", **extra}


def _default_sigint() -> None:
    """A suite started as a background job has SIGINT ignored, and a child would inherit it: Ctrl-C as in a terminal."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _spawn(*args: str, **env: str) -> pexpect.spawn:
    return pexpect.spawn(sys.executable, ["-m", "causalplan", *args], env=_env(**env), encoding="utf-8",
                         dimensions=(40, 100), timeout=120, preexec_fn=_default_sigint)


def _quit(child: pexpect.spawn) -> None:
    """Answer ``q`` at the next prompt and wait for the end."""
    child.expect(r"\[q\]uit > ")
    child.sendline("q")
    child.expect(pexpect.EOF)


#: The first frame may take this many times as long as the bare interpreter's start, measured just before
#: on the same machine (so the bound moves with the machine's load), and at least 1 s (the target: the working line within 1 s).
#: At a low load the first frame comes ~0.05 s after the spawn, the bare start takes ~0.02 s; before the
#: entry point drew the line ahead of the imports, it came after the whole package was imported (0.8 s
#: at load 0.5, 3–5 s at load 16: 40–100 bare starts).
BARE_STARTS = 10

#: Modules that take long to import (or pull in those that do): none of them is loaded at the first frame.
SLOW_MODULES = ["typer", "rich", "click", "numpy", "yaml", "pydantic", "sqlalchemy", "causalplan.objects",
                "causalplan.pomdp", "causalplan.llm", "causalplan.planners", "causalplan.experiments",
                "causalplan.assist", "causalplan.cli.application", "causalplan.cli.assist_cmd"]


def _bare_start() -> float:
    """Seconds from spawning the same interpreter in a pseudo-terminal (same environment) until it ends,
    doing nothing: the median of three, measured now."""
    times = []
    for _ in range(3):
        t0 = time.monotonic()
        child = pexpect.spawn(sys.executable, ["-c", "print('ready')"], env=_env(), encoding="utf-8", timeout=120)
        child.expect("ready")
        times.append(time.monotonic() - t0)
        child.expect(pexpect.EOF)
        child.close()
    return statistics.median(times)


def test_the_working_line_is_on_the_screen_within_a_second_before_the_slow_imports(tmp_path: Path) -> None:
    """The target: the working line within 1 s of `causalplan assist` starting. The bound is
    max(1 s, BARE_STARTS × the bare interpreter's start now), so a loaded machine does not fail it; and the
    frame was drawn before any slow module was imported (the entry point records ``sys.modules`` then)."""
    modules = tmp_path / "first_frame_modules.txt"
    bound = max(1.0, BARE_STARTS * _bare_start())
    t0 = time.monotonic()
    child = _spawn("assist", "--object", "wall_lamp", "--task", "troubleshooting", "--planner", "greedy", "--seed", "1",
                   "--store", str(tmp_path / "a.sqlite"), CAUSALPLAN_FIRST_FRAME_MODULES=str(modules))
    try:
        child.expect(r"starting the session … \d+\.\d s")
        first_frame = time.monotonic() - t0
        child.expect("new session 1 in ")
        _quit(child)
    finally:
        child.close(force=True)
    assert child.exitstatus == 0
    assert first_frame <= bound, f"first frame {first_frame:.2f} s after the spawn; bound {bound:.2f} s"
    loaded = set(modules.read_text(encoding="utf-8").split())
    assert "causalplan.cli.working" in loaded  # the record was taken at the line's first frame
    early = [m for m in SLOW_MODULES if m in loaded]
    assert not early, f"imported before the first frame: {early}"


def test_one_line_ticks_on_from_the_entry_point_into_the_command(tmp_path: Path) -> None:
    """The line the entry point drew is the one the assist command goes on with: its clock and its spinner
    go on (no second line, no restart at 0.0 s) until the planner is being loaded."""
    child = _spawn("assist", "--object", "wall_lamp", "--task", "troubleshooting", "--planner", "greedy", "--seed", "1",
                   "--store", str(tmp_path / "a.sqlite"))
    try:
        child.expect(r"\(loading the greedy planner\)")
        before = child.before
        _quit(child)
    finally:
        child.close(force=True)
    frames = re.findall(r"\r\x1b\[K(.) starting the session … (\d+\.\d) s", before)
    assert frames and "\n" not in before
    clock = [float(t) for _, t in frames]
    assert clock == sorted(clock) and clock.count(0.0) <= 1, clock
    spinner = "⠋⠙⠹⠸⠼⠴⠦⠧⠇⠏"
    assert [f for f, _ in frames] == [spinner[k % len(spinner)] for k in range(len(frames))]


def test_no_early_line_for_list_and_a_bad_option_wipes_it_before_the_error(tmp_path: Path) -> None:
    child = _spawn("assist", "--list", "--store", str(tmp_path / "a.sqlite"))
    child.expect(pexpect.EOF)
    child.close()
    assert "…" not in child.before and "\x1b" not in child.before
    assert child.exitstatus == 2  # no such store file: the one-line error
    child = _spawn("assist", "--object", "wall_lamp", "--colour", "red")
    child.expect(pexpect.EOF)
    child.close()
    assert child.exitstatus == 2
    # the line was drawn, then wiped: the error stands alone on its line, no traceback
    assert re.search(r"starting the session … \d+\.\d s\r\x1b\[K(?:[^\n]*\r\x1b\[K)?error: No such option: --colour",
                     child.before), repr(child.before)
    assert "Traceback" not in child.before


def test_the_working_line_is_shown_from_the_first_moment(tmp_path: Path) -> None:
    child = _spawn("assist", "--object", "wall_lamp", "--task", "troubleshooting", "--planner", "llm+hcm",
                   "--llm", f"scripted:{ANSWERS}", "--seed", "1", "--store", str(tmp_path / "a.sqlite"))
    try:
        # the first thing on the terminal is the working line with its clock, not the session's header
        child.expect(r"starting the session[^\r\n]*… \d+\.\d s")
        assert "new session" not in child.before and "Step 1" not in child.before
        child.expect("new session 1 in ")  # created after the planner was made: the line was there before
        child.expect(r"planning step 1 \(llm\+hcm\) … \d+\.\d s")  # and again while the first step is planned
        child.expect(r"\r\x1b\[K")  # wiped
        child.expect(r"Step 1 · Try this: Replace the Lightbulb\.")
        child.expect(r"\[q\]uit > ")
        child.sendline("n")
        child.expect(r"planning step 2 \(llm\+hcm\) … \d+\.\d s")  # between answers too
        child.expect(r"Step 2 · Try this: ")
        _quit(child)
    finally:
        child.close(force=True)
    assert child.exitstatus == 0


def test_no_working_line_when_the_output_is_piped(tmp_path: Path) -> None:
    import subprocess

    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(SRC), os.environ.get("PYTHONPATH", "")])}
    proc = subprocess.run([sys.executable, "-m", "causalplan", "assist", "--object", "wall_lamp", "--task",
                           "troubleshooting", "--planner", "greedy", "--seed", "1", "--store", str(tmp_path / "a.sqlite"),
                           "--answers", "y"], capture_output=True, text=True, timeout=120, env=env)
    assert proc.returncode == 0, proc.stderr
    assert "\x1b" not in proc.stdout and "planning step" not in proc.stdout and "…" not in proc.stdout
    assert re.search(r"Solved in 1 step: the fault was the ", proc.stdout)


def test_ctrl_c_while_the_command_line_is_imported_is_one_line(tmp_path: Path) -> None:
    """The first frame comes before the slow imports (about a second of them, hundreds of times the
    time a Ctrl-C takes to arrive): Ctrl-C then ends the command with one line and status 130, no traceback."""
    child = _spawn("assist", "--object", "wall_lamp", "--task", "troubleshooting", "--planner", "greedy",
                   "--store", str(tmp_path / "a.sqlite"))
    child.expect(r"starting the session … \d+\.\d s")
    child.sendintr()
    child.expect(pexpect.EOF)
    child.close()
    assert "Traceback" not in child.before and "interrupted" in child.before, repr(child.before)
    assert child.exitstatus == 130
