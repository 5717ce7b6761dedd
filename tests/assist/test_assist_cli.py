"""`causalplan assist` in the terminal: scripted answers, stdin, EOF, bad keys, resume, undo, skip, the report."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from typer.testing import CliRunner

from causalplan.assist import AssistSession, AssistStore
from causalplan.assist.store import default_store_path
from causalplan.cli import app
from causalplan.cli.assist_cmd import Answers, play
from causalplan.cli.experiment_cmd import assist_sessions
from causalplan.objects import load_object
from causalplan.report import build_report

WALL = load_object("wall_lamp")
BONUS = WALL.n_pairs + WALL.n_parts
runner = CliRunner()
NEW = ["assist", "--object", "wall_lamp", "--task", "troubleshooting", "--planner", "greedy", "--seed", "1"]
ANSWERS = Path(__file__).with_name("wall_lamp_answers.json")


def _assist(store: Path, *args: str, input: str | None = None) -> tuple[int, str]:
    result = runner.invoke(app, [*args, "--store", str(store)], input=input)
    assert "Traceback" not in result.output
    return result.exit_code, result.output


def test_scripted_answers_solve_a_session(tmp_path: Path) -> None:
    store = tmp_path / "a.sqlite"
    code, out = _assist(store, *NEW, "--answers", "n,n,y")
    assert code == 0, out
    assert "Step 1 · Try this: Replace the Lightbulb." in out
    assert "did it work? [y]es / [n]o / [s]kip (not now, or can't tell)" in out
    assert "Why: The causal model rates it the most likely cause left: the Lightbulb generates light" in out
    # 3 × 0.9 + 7 × 0.1: three tied causes, the same number each (it ranked the joint's 27 % above the Lightbulb's 26 %
    # while the step said "Replace the Lightbulb"); the step's cause first, and why it comes first
    assert "Most likely causes: Lightbulb\u00a026\u00a0%, Lightbulb–Cord joint\u00a026\u00a0%, Cord\u00a026\u00a0%" in out
    assert ("Equally likely causes: the Lightbulb, the Lightbulb–Cord joint and the Cord (26 % each); this one comes "
            "first because the planner picks one of equally likely causes at random") in " ".join(out.split())
    assert "Solved in 3 steps: the fault was the Lightbulb–Cord joint." in out
    assert "Reward" not in out and "starting the session" not in out  # no working line when piped
    row = AssistStore(store).sessions()[0]
    assert (row.status, row.steps, row.reward) == ("solved", 3, BONUS - 2)


def test_plain_words_by_default_and_the_papers_terms_with_explain(tmp_path: Path) -> None:
    store = tmp_path / "a.sqlite"
    scripted = ["--planner", "llm+hcm", "--llm", f"scripted:{ANSWERS}"]
    code, out = _assist(store, *NEW[:5], *scripted, "--seed", "1", "--answers", "n,n,y")
    assert code == 0, out
    out = " ".join(out.split())
    words = set(re.findall(r"[a-z]+", out.split("seed 1", 1)[1].lower()))  # after the header line
    assert not words & {"case", "attribute", "attributes", "belief", "reward"}, words & {"case", "attribute", "belief"}
    assert "The LLM suggested it, and the causal model agrees" in out
    # step 2: the LLM named the Backplate, the causal model chose another step: the LLM's reason is not shown
    assert "backplate holds the lamp body" not in out and 'The LLM suggested "Replace the Backplate"' in out
    code, out = _assist(store, *NEW[:5], *scripted, "--seed", "1", "--answers", "n,n,y", "--explain")
    assert code == 0, out
    out = " ".join(out.split())  # the lines are wrapped to the terminal's width
    assert "(case 3)" in out and "(case 2): its belief rose from 0.10 to 0.40" in out and "Belief: " in out
    assert "The LLM's reason (for Replace(Backplate)): The backplate holds the lamp body" in out
    assert f"Reward {BONUS - 2} / {BONUS}" in out


def test_text_is_wrapped_to_the_terminal_and_step_numbers_go_on_after_a_skip(tmp_path: Path) -> None:
    store = tmp_path / "a.sqlite"
    result = runner.invoke(app, [*NEW, "--answers", "s,n,n,y", "--store", str(store)], env={"COLUMNS": "40"})
    assert result.exit_code == 0, result.output
    lines = result.output.splitlines()
    long = [x for x in lines if len(x) > 40 and "/" not in x]  # paths are never broken
    assert not long, long
    numbers = re.findall(r"^Step (\d+) · Try this", result.output, flags=re.M)
    assert numbers == ["1", "2", "3", "4"]  # a skip does not repeat the number (it did)


def test_assembly_done_asks_to_confirm_while_connections_are_expected(tmp_path: Path) -> None:
    store = tmp_path / "a.sqlite"
    args = ["assist", "--object", "wall_lamp", "--task", "assembly", "--planner", "greedy", "--seed", "0"]
    code, out = _assist(store, *args, "--answers", "d,n,n,d,y")
    assert code == 0, out
    assert out.count("The causal model still expects") == 2 and "Is the object complete all the same?" in out
    assert "not done: answer the step with y (it connected) or n" in out
    assert "Assembled in 2 steps. You said it was complete; the causal model expected more, not made: " in out
    assert [s.answer for s in AssistStore(store).steps(1)] == ["n", "d"]


def test_stdin_garbage_and_empty_lines_lose_nothing(tmp_path: Path) -> None:
    store = tmp_path / "a.sqlite"
    code, out = _assist(store, *NEW, input="x\n\nmaybe\nn\n???\nq\n")
    assert code == 0, out
    flat = " ".join(out.split())
    assert ("'x' is not an answer here; type y = it worked, n = it did not, s = skip: not now, or you cannot tell "
            "(offered again later), u = undo the last answer, w = why this step, q = quit (the session is kept)") in flat
    assert "(an empty line) type y = it worked" in flat and "'maybe' is not an answer" in flat
    assert "session 1 is stored (ongoing); continue with: causalplan assist --resume 1" in out
    assert [s.answer for s in AssistStore(store).steps(1)] == ["n"]


def test_eof_ends_the_session_cleanly_and_stored(tmp_path: Path) -> None:
    store = tmp_path / "a.sqlite"
    code, out = _assist(store, *NEW, input="n\nn\n")  # then EOF (Ctrl-D)
    assert code == 0 and "session 1 is stored (ongoing)" in out
    row = AssistStore(store).session(1)
    assert row.steps == 2 and row.pending is not None  # the third suggestion was shown, and kept


def test_resume_after_quitting(tmp_path: Path) -> None:
    store = tmp_path / "a.sqlite"
    _assist(store, *NEW, "--answers", "n,q")
    code, out = _assist(store, "assist", "--resume", "1", "--answers", "n,y")
    assert code == 0, out
    assert "history:" in out and "Replace the Lightbulb." in out.split("history:")[1]
    assert "Solved in 3 steps" in out
    code, out = _assist(store, "assist", "--list")
    assert code == 0 and "solved" in out and "wall_lamp" in out and "greedy" in out


def test_undo_and_skip_from_the_terminal(tmp_path: Path) -> None:
    store = tmp_path / "a.sqlite"
    code, out = _assist(store, *NEW, "--answers", "u,n,u,s,w,y")
    assert code == 0, out
    assert "   nothing to undo" in out and out.count("undone: the last answer was taken back") == 1
    assert "undone: the last answer was taken back" in out
    flat = " ".join(out.split())
    assert "Skipped for now: the Lightbulb (step 1) — not ruled out; offered again once" in flat  # w after the skip
    steps = AssistStore(store).steps(1)
    assert [s.answer for s in steps] == ["s", "y"]
    assert [s.step.reward for s in steps] == [0, BONUS]  # a skip costs nothing; solved in one step
    assert "Solved in 1 step (and 1 skip): the fault was the Cord. Skipped: Replace the Lightbulb." in out


def test_ctrl_c_keeps_every_answer(tmp_path: Path) -> None:
    st = AssistStore(tmp_path / "a.sqlite")
    from causalplan.assist import create_session

    session = create_session(st, "wall_lamp", "troubleshooting", "greedy", seed=1)
    lines = iter(["n"])

    def read(prompt: str) -> str:
        try:
            return next(lines)
        except StopIteration:
            raise KeyboardInterrupt from None

    assert play(session, Answers(None, read=read), "") == 130
    assert AssistSession(st, session.id).n_answered == 1


def test_bad_invocations_are_one_line_errors(tmp_path: Path) -> None:
    store = tmp_path / "a.sqlite"
    code, out = _assist(store, "assist", "--list")
    assert code == 2 and "no such file" in out and not store.exists()  # --list and --resume create no store
    code, out = _assist(store, "assist", "--resume", "1")
    assert code == 2 and "no such file" in out and not store.exists()
    assert _assist(store, *NEW, "--answers", "q")[0] == 0
    before = [(s.answer, s.step) for s in AssistStore(store).steps(1)]
    for args, message in [
        ([*NEW[:5], "--planner", "oracle"], "needs the hidden ground truth"),
        (["assist", "--resume", "9"], "no session 9"),
        (["assist"], "give --object and --task"),
        (["assist", "--resume", "1", "--object", "wall_lamp"], "--resume continues a stored session"),
        (["assist", "--resume", "1", "--seed", "7", "--llm", "scripted:x.json", "-o", "alpha=0.1"],
         "give it without --llm, --seed, --option"),
        (["assist", "--resume", "1", "--causal-model", "none"], "give it without --causal-model"),
        (["assist", "--list", "--seed", "3"], "--list lists the stored sessions: give it alone"),
        (["assist", "--list", "--answers", "y"], "--list lists the stored sessions: give it alone"),
        (["assist", "--object", "nope", "--task", "troubleshooting", "--planner", "greedy"], "unknown object 'nope'"),
        ([*NEW, "--answers", "n,x,y"], "--answers: 'x' (answer 2) is not an answer; use y, n, s, d, u, w, m, q"),
    ]:
        code, out = _assist(store, *args)
        assert code == 2, (args, out)
        lines = [x for x in out.splitlines() if x.strip()]
        assert len(lines) == 1 and lines[0].startswith("error: ") and message in lines[0], out
    for args in ([*NEW[:-1], str(2**63)], ["assist", "--resume", str(2**63)], ["assist", "--resume", "0"]):
        code, out = _assist(store, *args)  # typer's range check: a usage line, exit 2, no OverflowError
        assert code == 2 and "Invalid value" in out, (args, out)
    result = runner.invoke(app, [*NEW, "--store", ""])
    assert result.exit_code == 2 and "--store ''" in result.output
    assert [(s.answer, s.step) for s in AssistStore(store).steps(1)] == before  # nothing stored was touched


def test_a_session_changed_by_the_browser_meanwhile_carries_on(tmp_path: Path) -> None:
    """The suggestion is stored as pending under the session's revision; if a browser tab wrote first, the
    terminal reloads and shows the session as it is now (it exited with an error before)."""
    from causalplan.assist.store import SessionChanged

    store = tmp_path / "a.sqlite"
    assert _assist(store, *NEW, "--answers", "n")[0] == 0
    session = AssistSession(AssistStore(store), 1)
    real, calls = session.suggest, []

    def suggest():  # type: ignore[no-untyped-def]
        calls.append(1)
        if len(calls) == 1:
            other = AssistSession(AssistStore(store), 1)
            other.answer("n")  # the browser answers the pending suggestion first
            session.reload()
            raise SessionChanged("session 1 was changed elsewhere meanwhile; it is shown as it is now")
        return real()

    session.suggest = suggest  # type: ignore[method-assign]
    assert play(session, Answers("y"), "") == 0
    assert [s.answer for s in AssistStore(store).steps(1)] == ["n", "n", "y"]
    assert AssistStore(store).session(1).status == "solved"


def test_own_object_file(tmp_path: Path) -> None:
    lamp = tmp_path / "my_lamp.yaml"
    lamp.write_text(Path(__file__).with_name("my_lamp.yaml").read_text(encoding="utf-8"), encoding="utf-8")
    store = tmp_path / "a.sqlite"
    code, out = _assist(store, "assist", "--object", str(lamp), "--task", "troubleshooting", "--planner", "greedy",
                        "--seed", "0", "--answers", "n,q")
    assert code == 0, out
    assert "my lamp · troubleshooting — The lamp does not light" in out
    lamp.unlink()  # the session keeps the file's text: it resumes without it
    code, out = _assist(store, "assist", "--resume", "1", "--answers", "y")
    assert code == 0 and "Solved in 2 steps" in out


def test_default_store_is_in_the_data_folder(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("XDG_DATA_HOME", str(tmp_path / "data"))
    assert default_store_path() == tmp_path / "data" / "causalplan" / "assist.sqlite"
    result = runner.invoke(app, [*NEW, "--answers", "y"])
    assert result.exit_code == 0, result.output
    assert AssistStore(default_store_path()).session(1).status == "solved"


def test_the_report_shows_sessions_like_episodes(tmp_path: Path) -> None:
    store = tmp_path / "a.sqlite"
    _assist(store, *NEW, "--answers", "n,n,y")
    _assist(store, *NEW, "--answers", "n,s,y")
    _assist(store, *NEW, "--answers", "n,s,q")  # not finished: left out (it counted as an unsolved episode)
    result = build_report(store, tmp_path / "report", sessions=assist_sessions)  # what `causalplan report` passes
    html = result.html.read_text(encoding="utf-8")
    assert html.count('<details class="episode"') == 2
    assert "session 1 (solved)" in html and "session 2 (solved)" in html and "session 3" not in html
    assert "1 unfinished session is left out" in html
    assert ">skip<" in html  # the skipped step's kind
    cells = (tmp_path / "report" / "cells.csv").read_text(encoding="utf-8")
    assert "greedy" in cells and "wall_lamp" in cells


def test_the_tutorial_lamp_loads_and_is_the_test_lamp(tmp_path: Path) -> None:
    page = (Path(__file__).resolve().parents[2] / "docs" / "tutorials" / "own-object.md").read_text(encoding="utf-8")
    section = page.split("## The assistant", 1)[1]
    (block,) = re.findall(r"```yaml\n(.*?)```", section, flags=re.S)
    assert block == Path(__file__).with_name("my_lamp.yaml").read_text(encoding="utf-8")
    path = tmp_path / "my_lamp.yaml"
    path.write_text(block, encoding="utf-8")
    lamp = load_object(path)
    assert lamp.parts == ("Plug", "Cord", "Switch", "Bulb") and len(lamp.connections) == 3
    assert "causalplan assist --object" in section and "causalplan serve" in section
    assert (Path(__file__).resolve().parents[2] / "docs" / "img" / "serve.png").is_file()


def test_a_read_only_store_is_a_one_line_error_and_keeps_its_steps(tmp_path: Path) -> None:
    store = tmp_path / "a.sqlite"
    assert _assist(store, *NEW, "--answers", "n")[0] == 0
    read_only = f"sqlite:///file:{store}?mode=ro&uri=true"  # as a read-only file or mount opens (root ignores modes)
    result = runner.invoke(app, ["assist", "--resume", "1", "--store", read_only, "--answers", "n"])
    lines = [x for x in result.output.splitlines() if x.startswith("error: ")]
    assert result.exit_code == 2 and "Traceback" not in result.output, result.output
    assert len(lines) == 1 and "cannot be written" in lines[0] and "attempt to write a readonly database" in lines[0]
    assert [s.answer for s in AssistStore(store).steps(1)] == ["n"]
    result = runner.invoke(app, ["assist", "--list", "--store", read_only])
    assert result.exit_code == 0 and "ongoing" in result.output  # reading still works
