"""A server's text is untrusted: a body of deeply nested JSON is a malformed response (retried, then one line); a
lone surrogate in an answer (JSON's ``"\\ud800"``) becomes U+FFFD where it comes in, so it is cached, stored,
reported and printed; terminal control sequences and bidi controls in an answer or an error message reach the
terminal as escapes (``\\x1b``), never as what they would do there."""

from __future__ import annotations

import json
import logging
from pathlib import Path

import pytest
from fake_server import fake_server
from typer.testing import CliRunner

from causalplan.errors import BackendError
from causalplan.llm.backends.base import LLMRequest, LLMResponse, Message
from causalplan.llm.wrappers import RetryingBackend
from causalplan.untrusted import printable, valid_text
from cli_helpers import one_error

pytest.importorskip("openai")

REQUEST = LLMRequest(messages=(Message(role="user", content="hi"),))
#: What a terminal would obey: clear the screen, set the window title (OSC … BEL), ring, reorder, overwrite.
HOSTILE = "\x1b[2J\x1b]0;owned\x07 \u202eevil\u202c \r\x08\x9b31m"
RAW = ("\x1b", "\x07", "\u202e", "\u202c", "\r", "\x08", "\x9b")
RUN = ["run", "--object", "wall_lamp", "--task", "troubleshooting", "--fault", "Lightbulb", "--planner", "llm",
       "--llm", "openai:fake", "--no-cache"]


def _answer(reasoning: str, part: str = "Lightbulb", *, escaped: bool = False) -> str:
    """An answer's text; ``escaped``: its odd characters written as JSON escapes (``\\ud800``) in the text, else
    as they are (the HTTP body's JSON then carries the escape: the content decodes to the character)."""
    value = {"reasoning": reasoning, "next_step": {"action": "Replace", "parts": [part]}}
    return json.dumps(value, ensure_ascii=escaped)


def _backend(url: str, attempts: int = 2) -> RetryingBackend:
    from causalplan.llm.backends.openai_compat import OpenAICompatBackend

    return RetryingBackend(OpenAICompatBackend("fake", base_url=url, timeout_s=30), attempts=attempts, sleep=lambda s: None)


@pytest.mark.parametrize("mode", ["deep-json", "deep-json-500"])
def test_deeply_nested_json_is_a_malformed_response_retried_then_one_error(mode: str) -> None:
    with fake_server([mode, "ok"]) as srv:  # retried: the second answer is read
        assert _backend(srv.url).generate(REQUEST).text == json.loads(json.dumps(srv.answer))
    with fake_server(mode) as srv:
        with pytest.raises(BackendError) as info:
            _backend(srv.url).generate(REQUEST)
        assert srv.chat_calls == 2
    message = str(info.value)
    assert "gave up after 2 attempts" in message and len(message) < 400, message
    if mode == "deep-json":
        assert "malformed response: JSON nested too deeply" in message, message


def test_deeply_nested_json_from_the_command_line_is_one_line(tmp_path: Path) -> None:
    from causalplan.cli import app

    with fake_server("deep-json") as srv:
        result = CliRunner().invoke(app, [*RUN, "--base-url", srv.url, "-o", "retries=2"])
    one_error(result, "gave up after 2 attempts", "JSON nested too deeply")


def test_a_lone_surrogate_becomes_the_replacement_character() -> None:
    assert valid_text("a\ud800b\udfffc") == "a\ufffdb\ufffdc"
    assert valid_text("😀 é") == "😀 é"  # a pair JSON escapes is one character once decoded: kept
    assert json.loads('"\\ud83d\\ude00"') == "😀"
    assert LLMResponse(text="x\udc80", model="m\ud800", system_fingerprint="\udbff").text == "x\ufffd"  # any backend
    with fake_server("ok", answer=_answer("bulb \ud800 or \ud83d\ude00")) as srv:
        response = _backend(srv.url).generate(REQUEST)
    assert "\ud800" not in response.text and "bulb \ufffd or 😀" in response.text
    response.text.encode("utf-8")  # the test: this raised UnicodeEncodeError


@pytest.mark.parametrize(("what", "answer"), [
    ("in the HTTP body", _answer("the bulb \udc9d")),
    ("in the body, a part", _answer("x", "Light\ud800bulb")),
    ("escaped in the answer, a part", _answer("x", "Light\ud800bulb", escaped=True)),  # into the next prompt
    ("escaped in the answer, the reasoning", _answer("the bulb \udc9d", escaped=True)),
    ("free text", "Replace the Lightbulb\udfff now"),
])
def test_a_lone_surrogate_in_an_answer_is_a_run_like_any(what: str, answer: str) -> None:
    from causalplan.cli import app

    for planner in ("llm", "llm+hcm"):
        with fake_server("ok", answer=answer) as srv:
            result = CliRunner().invoke(app, [*RUN[:8], planner, *RUN[9:], "--base-url", srv.url])
        assert result.exit_code == 0, (what, planner, result.output, result.exception)
        assert "solved" in result.stdout or "step limit" in result.stdout


def test_a_lone_surrogate_answer_runs_is_stored_and_reported(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from causalplan.cli import app
    from causalplan.experiments import load_config, run_experiment
    from causalplan.report.build import build_report

    monkeypatch.setenv("CAUSALPLAN_CACHE_DIR", str(tmp_path / "cache"))
    with fake_server(["ok", "ok", "ok"], answers=[_answer("the bulb \udc9d", "Light\ud800bulb", escaped=True),
                                                  _answer("the bulb \udc9d")]) as srv:
        result = CliRunner().invoke(app, [*RUN, "--base-url", srv.url])
        assert result.exit_code == 0, result.output
        assert "the bulb \ufffd" in result.stdout or "the bulb \\udc9d" in result.stdout
        config = tmp_path / "s.yaml"
        config.write_text(
            "name: surrogate\nobjects: [wall_lamp]\ntasks: [troubleshooting]\nruns: 1\nfaults: 1\nseed: 1\n"
            f"planners:\n  - name: llm\n    options: {{llm: 'openai:fake', base_url: '{srv.url}'}}\n"
        )
        summary = run_experiment(load_config(config), tmp_path / "s.sqlite", progress=False, workers=1)
    assert summary.played == 1
    report = build_report(tmp_path / "s.sqlite", tmp_path / "report")
    assert report.html.is_file()


def test_printable_escapes_what_a_terminal_would_obey() -> None:
    assert printable(HOSTILE) == "\\x1b[2J\\x1b]0;owned\\x07 \\u202eevil\\u202c \\r\\x08\\x9b31m"
    assert printable("line\nnext\ttab") == "line\\nnext\\ttab"
    assert printable("line\nnext\ttab\r", lines=True) == "line\nnext\ttab\\r"
    assert printable("x\ud800\u2028") == "x\\ud800\\u2028"
    plain = "Lamp body — ß, 😀, é, 日本"
    assert printable(plain) is plain or printable(plain) == plain
    assert printable(printable(HOSTILE)) == printable(HOSTILE)


def test_an_answer_with_terminal_controls_reaches_run_s_trace_escaped() -> None:
    from causalplan.cli import app

    # JSON writes the controls as escapes (harmless text); an answer in free text carries them as they are
    with fake_server("ok", answer=f"Replace the Lightbulb: the bulb {HOSTILE}\nnext line") as srv:
        result = CliRunner().invoke(app, [*RUN, "--base-url", srv.url])
    assert result.exit_code == 0, result.output
    assert not [c for c in RAW if c in result.stdout], repr(result.stdout)
    assert "the bulb \\x1b[2J\\x1b]0;owned\\x07 \\u202eevil\\u202c \\r\\x08\\x9b31m\nnext line" in result.stdout


@pytest.mark.parametrize("mode", ["server-error", "rate-limited"])
def test_an_error_message_with_terminal_controls_is_escaped_in_the_error_and_retry_lines(
    mode: str, caplog: pytest.LogCaptureFixture
) -> None:
    from causalplan.cli import app

    caplog.set_level(logging.INFO)
    with fake_server(mode, error_message=f"busy {HOSTILE}", retry_after="0") as srv:
        result = CliRunner().invoke(app, [*RUN, "--base-url", srv.url, "-o", "retries=2"])
    line = one_error(result, "gave up after 2 attempts", "busy \\x1b[2J")
    assert not [c for c in RAW if c in line], repr(line)
    retries = [r.getMessage() for r in caplog.records if "retry 1 in" in r.getMessage()]
    assert retries and not [c for c in RAW if c in retries[0]], retries
