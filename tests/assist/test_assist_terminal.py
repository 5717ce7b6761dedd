"""`causalplan assist` in a real terminal (a pseudo-terminal driven by pexpect): the working line is
there from the first moment — before the session exists, before the planner (and any model) is
loaded, before the first step is planned — and is wiped before the step is printed."""

from __future__ import annotations

import os
import re
import sys
from pathlib import Path

import pytest

pexpect = pytest.importorskip("pexpect", reason="pexpect is not installed (pip install 'causalplan[dev]')")

ANSWERS = Path(__file__).with_name("wall_lamp_answers.json")
SRC = Path(__file__).resolve().parents[2] / "src"


def _spawn(*args: str) -> pexpect.spawn:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(SRC), os.environ.get("PYTHONPATH", "")]),
           "COLUMNS": "100", "LINES": "40", "TERM": "xterm"}
    return pexpect.spawn(sys.executable, ["-m", "causalplan", *args], env=env, encoding="utf-8",
                         dimensions=(40, 100), timeout=120)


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
        child.expect(r"\[q\]uit > ")
        child.sendline("q")
        child.expect(pexpect.EOF)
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
