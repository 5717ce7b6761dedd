"""`causalplan assist` as a person with a broken wall lamp meets it, in a real terminal (pexpect, 100 columns):
"why" in plain words from the causal model with the paper's terms one choice further, one set of numbers,
ties shown as ties, "not now" that stays "not now", "I don't know", a finished session's last line, and
the first-run messages (suggestions for aliases and display words, the store kept in hints, --data-dir,
whole command summaries in --help)."""

from __future__ import annotations

import os
import re
import signal
import sys
from pathlib import Path

import pytest

pexpect = pytest.importorskip("pexpect", reason="pexpect is not installed (pip install 'causalplan[dev]')")

ANSWERS = Path(__file__).with_name("wall_lamp_answers.json")
SRC = Path(__file__).resolve().parents[2] / "src"
PROMPT = r"\[q\]uit > "
#: The paper's words, and its names for things, that a person asking "why" does not need.
JARGON = re.compile(r"\bcase \d|\bbelief\b|\battributes?\b|ok-but-overridden|ok-new|Replace\(|Inspect_and|"
                    r"Backplate-Lamp_body|Lamp_body|\bhcm\b|\bchance\b")


def _env(**extra: str) -> dict[str, str]:
    return {**os.environ, "PYTHONPATH": os.pathsep.join([str(SRC), os.environ.get("PYTHONPATH", "")]),
            "COLUMNS": "100", "LINES": "40", "TERM": "xterm", **extra}


def _default_sigint() -> None:
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _spawn(*args: str, columns: int = 100) -> pexpect.spawn:
    return pexpect.spawn(sys.executable, ["-m", "causalplan", *args], env=_env(COLUMNS=str(columns)), encoding="utf-8",
                         dimensions=(40, columns), timeout=120, preexec_fn=_default_sigint)


def _flat(text: str) -> str:
    """The screen's text without colours, working-line frames and line wrapping."""
    text = re.sub(r"\x1b\[[0-9;]*[A-Za-z]", "", text).replace("\r", "")
    return " ".join(text.replace("\u00a0", " ").split())


def _answer(child: pexpect.spawn, line: str) -> str:
    """Wait for the prompt, send ``line``; what was on the screen before the prompt."""
    child.expect(PROMPT)
    before = child.before
    child.sendline(line)
    return _flat(before)


def _shares(text: str) -> list[tuple[str, int]]:
    """The "Most likely causes" of a screen, as (cause, %)."""
    line = text.rsplit("Most likely causes: ", 1)[1]
    return [(m[0].strip(), int(m[1])) for m in re.findall(r"([A-Z][A-Za-z –]+?) (\d+) %", line.split(" did it work?")[0])]


def _session(tmp_path: Path, *extra: str) -> pexpect.spawn:
    return _spawn("assist", "--object", "wall_lamp", "--task", "troubleshooting", "--seed", "1",
                  "--store", str(tmp_path / "a.sqlite"), *extra)


def test_why_answers_in_plain_words_and_the_papers_terms_are_one_choice_further(tmp_path: Path) -> None:
    """Step 2 of the scripted llm+hcm session: the LLM named the Backplate, the causal model chose the Cord.
    `w` used to print "case 2", "belief rose from 0.10 to 0.40", "attribute", "ok-but-overridden",
    `Replace(Backplate)` and a "chance" list summing to 3.1."""
    child = _session(tmp_path, "--planner", "llm+hcm", "--llm", f"scripted:{ANSWERS}")
    try:
        _answer(child, "n")
        view = _answer(child, "w")  # step 2, as shown
        why = _answer(child, "m")  # what `w` printed
        more = _answer(child, "q")  # what `m` printed
        child.expect(pexpect.EOF)
    finally:
        child.close(force=True)
    assert "Step 2 · Try this: Replace the Cord." in view
    found = JARGON.findall(why)
    assert not found, (found, why)
    for said in ("What it does: the Cord supplies electricity.",
                 'the problem is: "No light is being produced". The causal model (expert) names 3 causes of it',
                 "Ruled out by your answers: the Lightbulb (step 1: replacing it did not help).",
                 'The LLM suggested "Replace the Backplate". It was not followed: the causal model does not name the '
                 "Backplate; the suggestion raised its share to 15 %, still below this step's 33 %.",  # 0.4 and 0.9 of 2.8
                 'The LLM\'s reason for its suggestion: "The backplate holds the lamp body; if it is loose the lamp '
                 'may not work."',
                 "(type m for more: the planner's own terms and numbers)"):
        assert said in why, (said, why)
    # one set of numbers: "why" lists the step view's shares (of 100: 0.9, 0.9 and 0.4 of 2.8)
    assert _shares(why) == _shares(view) and _shares(view)[:3] == [("Cord", 33), ("Lightbulb–Cord joint", 33), ("Backplate", 15)]
    # the paper's terms are there, on the explicit choice, and the belief is not called a chance
    assert "(case 2): its belief rose from 0.10 to 0.40" in more and "Replace(Backplate)" in more
    assert "not a chance: they need not add up to 1" in more and "the chance that each attribute" not in more


def test_tied_causes_are_shown_as_ties_with_the_steps_cause_first_and_why(tmp_path: Path) -> None:
    """Three causes at 0.9 of 3.4: the list ranked `Lightbulb–Cord joint 27 %` above `Lightbulb 26 %` while
    the step said "Replace the Lightbulb"."""
    child = _session(tmp_path, "--planner", "greedy")
    try:
        view = _answer(child, "q")
        child.expect(pexpect.EOF)
    finally:
        child.close(force=True)
    assert "Step 1 · Try this: Replace the Lightbulb." in view
    assert _shares(view)[:4] == [("Lightbulb", 26), ("Lightbulb–Cord joint", 26), ("Cord", 26),
                                 ("Backplate–Lamp body joint", 3)]
    assert ("Equally likely causes: the Lightbulb, the Lightbulb–Cord joint and the Cord (26 % each); this one comes "
            "first because the planner picks one of equally likely causes at random (from the session's seed).") in view


def test_not_now_stays_not_now_when_a_step_is_skipped_twice(tmp_path: Path) -> None:
    """Greedy, seed 1: the Lightbulb fails, the Cord is skipped, the joint fails, the Cord is offered again and
    skipped again. The second skip said "it is offered again when nothing more likely is left" (it never
    is), the Cord vanished from the likely causes as if ruled out, and the others' shares jumped."""
    child = _session(tmp_path, "--planner", "greedy")
    try:
        _answer(child, "n")
        first = _answer(child, "s")  # step 2: the Cord
        third = _answer(child, "n")  # step 3: the joint
        again = _answer(child, "s")  # step 4: the Cord, offered again
        after = _answer(child, "q")  # step 5
        child.expect(pexpect.EOF)
    finally:
        child.close(force=True)
    assert "Step 2 · Try this: Replace the Cord." in first
    assert "skipped for now: it is offered again when nothing more likely is left" in third  # the first skip's words
    assert "Step 4 · Try this: Replace the Cord." in again and "You skipped this step earlier" in again
    said = after.split("Step 5", 1)[0]
    assert "skipped again: it is set aside — not offered again, not ruled out either" in said
    assert "offered again when nothing more likely is left" not in said
    before_shares, after_shares = dict(_shares(again)), dict(_shares(after))
    assert after_shares["Cord"] == before_shares["Cord"] == 57  # still listed, at its share (0.9 of 1.6)
    assert "Cord 57 % (skipped twice)" in after and "Cord 57 % (skipped for now)" in again
    others = [k for k in after_shares if k != "Cord" and k in before_shares]
    assert len(others) >= 4 and all(after_shares[k] == before_shares[k] == 6 for k in others)  # nobody jumped to 14 %


def test_i_dont_know_is_a_skip_and_the_hint_says_what_s_means(tmp_path: Path) -> None:
    child = _session(tmp_path, "--planner", "greedy")
    try:
        _answer(child, "maybe")
        hint = _answer(child, "I don't know")
        _answer(child, "not sure")
        _answer(child, "Can't tell.")
        screen = _answer(child, "q")
        child.expect(pexpect.EOF)
    finally:
        child.close(force=True)
    assert ("'maybe' is not an answer here; type y = it worked, n = it did not, s = skip: not now, or you cannot tell "
            "(offered again later), u = undo the last answer, w = why this step, q = quit (the session is kept)") in hint
    assert "not an answer" not in screen  # "I don't know", "not sure", "can't tell": three skips
    assert screen.count("skipped for now") >= 3 and "Step 4 · Try this:" in screen


def test_a_finished_session_says_how_to_look_at_it_again_not_to_continue(tmp_path: Path) -> None:
    store = tmp_path / "a.sqlite"
    child = _session(tmp_path, "--planner", "greedy")
    try:
        _answer(child, "y")
        end = _answer(child, "q")
        child.expect(pexpect.EOF)
        end += " " + _flat(child.before)
    finally:
        child.close(force=True)
    assert "Solved in 1 step: the fault was the Lightbulb." in end
    assert "continue with" not in end
    assert f"session 1 is finished (solved) and stored; to look at it again: causalplan assist --resume 1 --store {store}" in end


def _error(*args: str) -> str:
    """The one line a bad invocation prints (exit status 2)."""
    child = _spawn(*args)
    child.expect(pexpect.EOF)
    child.close()
    assert child.exitstatus == 2, child.before
    return _flat(child.before).split("error: ", 1)[1]


def test_a_fault_named_by_a_word_of_it_gets_a_suggestion() -> None:
    """`--fault Bulb` got no suggestion (the ratio to "Lightbulb" is 0.62)."""
    assert "'Bulb' is not a fault location (did you mean 'Lightbulb'?)" in _error(
        "run", "--object", "wall_lamp", "--task", "troubleshooting", "--planner", "greedy", "--fault", "Bulb")


def test_an_object_named_by_a_word_of_its_display_name_gets_suggestions(tmp_path: Path) -> None:
    assert "unknown object 'lamp' (did you mean 'wall_lamp', 'desk_lamp' or 'kerosene_lamp'?)" in _error(
        "assist", "--object", "lamp", "--task", "troubleshooting", "--planner", "greedy", "--store",
        str(tmp_path / "a.sqlite"))


def test_the_hint_after_a_missing_session_keeps_the_store(tmp_path: Path) -> None:
    store = tmp_path / "a.sqlite"
    child = _session(tmp_path, "--planner", "greedy")
    _answer(child, "q")
    child.expect(pexpect.EOF)
    child.close()
    assert f"no session 99 in sqlite:///{store}; `causalplan assist --list --store {store}` shows them" in _error(
        "assist", "--resume", "99", "--store", str(store))


def test_assist_has_the_data_dir_its_crowd_error_names(tmp_path: Path) -> None:
    """The missing crowd data's message says "set CAUSALPLAN_BASU2025_DIR (or --data-dir)": assist had no --data-dir."""
    empty = tmp_path / "no-data"
    empty.mkdir()
    crowd = _error("assist", "--object", "wall_lamp", "--task", "troubleshooting", "--planner", "greedy",
                   "--causal-model", "crowd#3", "--data-dir", str(empty), "--store", str(tmp_path / "a.sqlite"))
    assert f"the data folder {empty} holds no basu2025 manifest" in crowd
    child = _spawn("assist", "--help")
    child.expect(pexpect.EOF)
    assert "--data-dir" in child.before and "crowd#K" in _flat(child.before)


def test_help_lists_every_commands_whole_summary(tmp_path: Path) -> None:
    child = _spawn("--help", columns=80)
    child.expect(pexpect.EOF)
    child.close()
    text = child.before.replace("\r", "")
    commands = text.split("Commands:", 1)[1]
    assert "..." not in commands, commands
    assert "Help a person troubleshoot or assemble a real object: suggest a step, ask whether it worked, store it." in (
        " ".join(commands.split()))
    assert max(len(x) for x in text.splitlines()) <= 80  # wrapped to the terminal, not cut
