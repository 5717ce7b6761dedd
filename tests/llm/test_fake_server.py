"""The OpenAI-compatible backend against a fake server (tests/llm/fake_server.py): the faults it
must survive — malformed 200s, null/empty content, the answer-length limit, Retry-After and the
step budget, the response cache's key — through the real SDK and the real HTTP stack. Fast."""

from __future__ import annotations

import contextlib
import email.utils
import socket
import time

import pytest

pytest.importorskip("openai")

from fake_server import DEFAULT_ANSWER, MODES, FakeServer, fake_server

from causalplan import load_object, make_planner, run_episode, troubleshooting_problem
from causalplan.errors import BackendError, CausalplanError, StepTimeoutError, TransientBackendError
from causalplan.llm import CachedBackend, GenerationSettings, LLMRequest, Message, ResponseCache, RetryingBackend
from causalplan.llm.backends.base import DEFAULT_MAX_TOKENS, DEFAULT_REASONING_MAX_TOKENS
from causalplan.llm.backends.openai_compat import OpenAICompatBackend, retry_after_s
from causalplan.llm.parsing import FailureClass
from causalplan.llm.wrappers import MAX_RETRY_AFTER_S

REQ = LLMRequest(messages=(Message(role="user", content="which part?"),))
SCHEMA_REQ = LLMRequest(messages=REQ.messages, settings=GenerationSettings(response_schema={"type": "object"}))
KEY = "sk-TESTSECRET0123456789abcdef"


def stack(url: str, *, attempts: int = 3, timeout_s: float = 5.0, step_timeout_s: float | None = 30.0, sleeps=None, **kw):
    """Retries ∘ OpenAI-compatible backend, without real waits (``sleeps`` records them)."""
    backend = OpenAICompatBackend("fake", base_url=url, api_key=KEY, timeout_s=timeout_s, **kw)
    record = sleeps.append if sleeps is not None else (lambda s: None)
    return RetryingBackend(backend, attempts=attempts, sleep=record, step_timeout_s=step_timeout_s)


def test_the_fake_server_has_every_mode():
    assert len(MODES) >= 13
    with pytest.raises(ValueError, match="unknown fake-server mode"):
        FakeServer("nonsense")


# ----- §1 malformed 200 responses, §2 null / empty content ---------------------------------------
MALFORMED = {
    "empty-choices": "no choices",
    "non-json": "a body that is not JSON",
    "html-page": "a text/html body instead of JSON",
    "no-message": "a choice without a message",
    "null-content": "null message content",
    "empty-content": "empty message content",
}


@pytest.mark.parametrize("mode", list(MALFORMED))
def test_a_malformed_200_is_retried_then_one_clear_error(mode):
    with fake_server(mode) as srv:
        with pytest.raises(BackendError) as info:
            stack(srv.url, attempts=3).generate(REQ)
        assert srv.chat_calls == 3  # bounded retries
    message = str(info.value)
    assert not isinstance(info.value, TransientBackendError)
    assert "gave up after 3 attempts" in message and MALFORMED[mode] in message
    assert f"127.0.0.1:{srv.port}/v1" in message  # names the endpoint
    assert "\n" not in message and "Traceback" not in message


@pytest.mark.parametrize("mode", list(MALFORMED))
def test_a_malformed_200_then_a_good_answer_recovers(mode):
    with fake_server([mode, "ok"]) as srv:
        response = stack(srv.url).generate(REQ)
        assert response.text == DEFAULT_ANSWER and srv.chat_calls == 2


@pytest.mark.parametrize("mode", ["null-content", "empty-content"])
def test_empty_content_is_never_cached(tmp_path, mode):
    cache = ResponseCache(tmp_path / "c.sqlite")
    with fake_server([mode, mode, "ok"]) as srv:
        cached = CachedBackend(stack(srv.url, attempts=2), cache)
        with pytest.raises(BackendError, match="message content"):
            cached.generate(REQ)
        assert len(cache) == 0
        # the server is fixed: the rerun asks it again (nothing cached) and stores the real answer
        fixed = cached.generate(REQ)
        assert fixed.text == DEFAULT_ANSWER and not fixed.cache_hit
        assert cached.generate(REQ).cache_hit
        assert len(cache) == 1 and srv.chat_calls == 3


def test_cached_backend_never_stores_an_empty_answer(tmp_path):
    from causalplan.llm import LLMResponse, ScriptedBackend

    cache = ResponseCache(tmp_path / "c.sqlite")
    b = CachedBackend(ScriptedBackend(["", "a"]), cache)
    assert b.generate(REQ).text == "" and len(cache) == 0
    assert b.generate(REQ).text == "a" and len(cache) == 1
    assert isinstance(b.generate(REQ), LLMResponse) and b.hits == 1


# ----- every mode, end to end --------------------------------------------------------------------
def test_every_mode_through_the_stack():
    outcomes = {}
    for mode in MODES:
        with fake_server(mode, hang_s=2.0) as srv:
            b = stack(srv.url, attempts=2, timeout_s=0.3)
            req = SCHEMA_REQ.model_copy(update={"settings": SCHEMA_REQ.settings.model_copy(update={"logprobs": True})})
            try:
                r = b.generate(req)
                outcomes[mode] = ("ok", r.finish_reason, r.response_format, r.token_logprobs is not None)
            except BackendError as exc:
                assert not isinstance(exc, TransientBackendError)
                assert f"127.0.0.1:{srv.port}" in str(exc) and KEY not in str(exc)
                outcomes[mode] = ("error", type(exc).__name__)
    assert outcomes["ok"] == ("ok", "stop", "json_schema", False)
    assert outcomes["ok-logprobs"] == ("ok", "stop", "json_schema", True)
    assert outcomes["truncated"][:2] == ("ok", "length")
    assert outcomes["500-then-ok"][0] == "ok"
    assert outcomes["schema-500"] == ("ok", "stop", "json_object_schema", True)  # fell back like llama_cpp.server
    for mode in [*MALFORMED, "rate-limited", "server-error", "hang", "unauthorized"]:
        assert outcomes[mode][0] == "error", mode


def test_a_401_that_echoes_the_key_never_prints_it():
    with fake_server("unauthorized") as srv:
        with pytest.raises(BackendError, match="API key was refused") as info:
            stack(srv.url).generate(REQ)
        assert srv.chat_calls == 1  # not retried
        assert KEY in srv.requests[0]["headers"]["authorization"]  # it was sent...
    assert KEY not in str(info.value) and "TESTSECRET" not in str(info.value)  # ...and is not printed
    assert "Bearer ***" in str(info.value)


# ----- §3 the answer-length limit -----------------------------------------------------------------
@pytest.fixture(scope="module")
def lamp():
    return troubleshooting_problem(load_object("wall_lamp"), "Lightbulb")


def _planner(srv, planner="llm", **options):
    model = options.pop("model", "fake")
    return make_planner(planner, llm=f"openai:{model}", base_url=srv.url, cache=False, retries=2, **options)


def test_max_tokens_is_sent_by_default_and_is_an_option(lamp, monkeypatch):
    monkeypatch.setenv("OPENAI_API_KEY", KEY)
    with fake_server("ok") as srv:
        result = run_episode(lamp, _planner(srv), seed=1)
        assert result.terminal and result.n_steps == 1  # Replace(Lightbulb) finds the fault
        assert srv.requests[-1]["body"]["max_tokens"] == DEFAULT_MAX_TOKENS == 160
        run_episode(lamp, _planner(srv, max_tokens=40), seed=1)
        assert srv.requests[-1]["body"]["max_tokens"] == 40
        planner = _planner(srv, model="o3-mini")
        assert planner.settings()["max_tokens"] == DEFAULT_REASONING_MAX_TOKENS
        run_episode(lamp, planner, seed=1)
        body = srv.requests[-1]["body"]
        assert body["max_completion_tokens"] == DEFAULT_REASONING_MAX_TOKENS and "max_tokens" not in body


def test_an_answer_cut_at_the_limit_is_truncated(lamp):
    with fake_server("truncated") as srv:
        result = run_episode(lamp, _planner(srv, max_tokens=12), seed=2)
    calls = [s.info.llm for s in result.steps]
    assert calls and all(c.failure == FailureClass.TRUNCATED and c.finish_reason == "length" for c in calls)
    assert not result.terminal


def test_an_empty_answer_cut_at_the_limit_says_raise_max_tokens():
    from causalplan.llm.backends import openai_compat

    body = {"choices": [{"message": {"content": ""}, "finish_reason": "length"}]}
    with pytest.raises(BackendError, match=r"max_completion_tokens=25000 before any text.*raise max_tokens") as info:
        openai_compat._response(body, "none", 0.1, False, "o3-mini", "api.openai.com", {"max_completion_tokens": 25000})
    assert not isinstance(info.value, TransientBackendError)


# ----- §4 Retry-After and the step budget ---------------------------------------------------------
def test_retry_after_seconds_is_honoured():
    sleeps: list[float] = []
    with fake_server(["rate-limited", "ok"], retry_after="7") as srv:
        assert stack(srv.url, sleeps=sleeps).generate(REQ).text == DEFAULT_ANSWER
    assert sleeps == [7.0]  # the server's wait, not the 1 s backoff


def test_retry_after_http_date_is_honoured_and_capped():
    sleeps: list[float] = []
    when = email.utils.formatdate(time.time() + 30, usegmt=True)
    with fake_server(["rate-limited", "rate-limited", "ok"], retry_after=when) as srv:
        stack(srv.url, sleeps=sleeps, attempts=3, step_timeout_s=None).generate(REQ)
    assert len(sleeps) == 2 and all(20 <= s <= 31 for s in sleeps)
    sleeps.clear()
    with fake_server(["rate-limited", "ok"], retry_after="3600") as srv:
        stack(srv.url, sleeps=sleeps, step_timeout_s=None).generate(REQ)
    assert sleeps == [MAX_RETRY_AFTER_S] == [60.0]


def test_retry_after_parsing():
    assert retry_after_s({"retry-after": "12"}) == 12.0
    assert retry_after_s({"retry-after-ms": "1500", "retry-after": "9"}) == 1.5
    assert retry_after_s({"retry-after": "soon"}) is None and retry_after_s({}) is None
    assert retry_after_s({"retry-after": "-3"}) is None
    past = email.utils.formatdate(time.time() - 100, usegmt=True)
    assert retry_after_s({"retry-after": past}) == 0.0


def test_a_wait_that_would_overrun_the_step_budget_stops_at_once():
    sleeps: list[float] = []
    with fake_server("rate-limited", retry_after="30") as srv:
        with pytest.raises(StepTimeoutError, match=r"step_timeout_s=5.*would overrun"):
            stack(srv.url, sleeps=sleeps, step_timeout_s=5).generate(REQ)
        assert sleeps == [] and srv.chat_calls == 1


def test_a_hung_server_is_bounded_by_the_step_budget():
    # The server answers after 4 s; the per-request timeout (30 s) is capped by the 1 s budget,
    # so the request is abandoned and the step stops with a clear error instead of answering.
    with fake_server("hang", hang_s=4.0) as srv:
        with pytest.raises(StepTimeoutError, match="step_timeout_s=1") as info:
            stack(srv.url, attempts=5, timeout_s=30.0, step_timeout_s=1.0).generate(REQ)
    assert "APITimeoutError" in str(info.value) or "no time left" in str(info.value)
    assert isinstance(info.value, BackendError) and not isinstance(info.value, TransientBackendError)


@pytest.mark.parametrize("mode", ["null-content", "html-page", "hang"])
def test_a_failing_endpoint_stores_no_episode(tmp_path, mode, monkeypatch):
    from causalplan.experiments import Store, load_config, run_experiment

    monkeypatch.setenv("CAUSALPLAN_CACHE_DIR", str(tmp_path / "cache"))
    with fake_server(mode, hang_s=3.0) as srv:
        config = tmp_path / "exp.yaml"
        config.write_text(
            "name: faulty\nobjects: [wall_lamp]\ntasks: [troubleshooting]\nruns: 1\nfaults: 1\nseed: 1\n"
            "planners:\n  - name: llm+hcm\n"
            f"    options: {{llm: 'openai:fake', base_url: '{srv.url}', retries: 2, timeout_s: 0.3, step_timeout_s: 1.0}}\n"
        )
        store = Store(tmp_path / "s.sqlite")
        with pytest.raises(CausalplanError, match=f"127.0.0.1:{srv.port}") as info:
            run_experiment(load_config(config), store, progress=False, workers=1)
    assert isinstance(getattr(info.value, "error", info.value), BackendError)  # the executor may wrap it
    assert store.count("faulty") == 0  # nothing stored as a result
    assert len(ResponseCache(tmp_path / "cache" / "llm_cache.sqlite")) == 0  # nothing cached


# ----- §5 the cache key: endpoint -----------------------------------------------------------------
def _dead_url() -> str:
    with contextlib.closing(socket.socket()) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    return f"http://127.0.0.1:{port}/v1"


def test_a_dead_endpoint_is_not_answered_from_another_servers_cache(tmp_path):
    cache = ResponseCache(tmp_path / "c.sqlite")
    with fake_server("ok") as srv:
        assert CachedBackend(stack(srv.url), cache).generate(REQ).text == DEFAULT_ANSWER
        # the same server spelt differently (trailing slash, credentials) shares the answers
        same = CachedBackend(stack(srv.url.replace("http://", "http://u:p@") + "/"), cache)
        assert same.generate(REQ).cache_hit
    with pytest.raises(BackendError, match="APIConnectionError"):
        CachedBackend(stack(_dead_url(), attempts=2), cache).generate(REQ)
    assert len(cache) == 1


def test_the_endpoint_is_in_the_backend_identity():
    b = OpenAICompatBackend("m", base_url="HTTP://user:pw@LocalHost:8000/v1/?api_key=zz", api_key=KEY)
    assert b.identity["endpoint"] == "http://localhost:8000/v1"
    assert OpenAICompatBackend("m", api_key=KEY).identity["endpoint"] == "https://api.openai.com:443/v1"


@pytest.mark.parametrize("mode", ["html-page", "empty-choices"])
def test_the_cli_prints_one_line_and_exits_2(mode, monkeypatch, tmp_path):
    from typer.testing import CliRunner

    from causalplan.cli import app

    monkeypatch.setenv("CAUSALPLAN_CACHE_DIR", str(tmp_path))
    with fake_server(mode) as srv:
        args = ["run", "--object", "wall_lamp", "--task", "troubleshooting", "--fault", "Lightbulb", "--planner", "llm",
                "--llm", "openai:fake", "--base-url", srv.url, "-o", "retries=2"]
        result = CliRunner().invoke(app, args)
        assert srv.chat_calls == 2
    errors = [line for line in result.output.splitlines() if line.startswith("error: ")]
    assert result.exit_code == 2 and len(errors) == 1
    assert f"127.0.0.1:{srv.port}/v1: malformed response: {MALFORMED[mode]}" in errors[0]
    assert "Traceback" not in result.output


# ----- a 200 that looks right but is not: trickled, impossible numbers, an echoed key --------------
@pytest.mark.parametrize("mode", ["trickle", "trickle-headers"])
def test_a_trickling_server_is_bounded_by_the_step_budget(mode):
    """httpx's timeout is per read: one byte every 50 ms never trips a 1 s timeout, and the answer took
    ~20 s and was accepted. The whole exchange is bounded now, and a step past its budget is no answer."""
    t0 = time.monotonic()
    with fake_server(mode, trickle_s=0.05) as srv:
        with pytest.raises(StepTimeoutError, match="step_timeout_s=2"):
            stack(srv.url, attempts=5, timeout_s=1.0, step_timeout_s=2.0).generate(REQ)
    assert time.monotonic() - t0 < 15  # bounded (a generous margin; the old code took ~20 s per attempt)


@pytest.mark.parametrize("mode", ["logprob-positive", "logprob-nan"])
def test_an_impossible_log_probability_is_a_malformed_answer(mode):
    """A log-probability of 2.0 made β = e² = 7.4 and a belief above 1; NaN made them NaN."""
    settings = GenerationSettings(logprobs=True)
    with fake_server(mode) as srv:
        with pytest.raises(BackendError, match=r"a token log-probability of .*a number ≤ 0"):
            stack(srv.url, attempts=2).generate(LLMRequest(messages=REQ.messages, settings=settings))
        assert srv.chat_calls == 2  # retried, then one error
    with fake_server([mode, "ok-logprobs"]) as srv:
        answer = stack(srv.url, attempts=2).generate(LLMRequest(messages=REQ.messages, settings=settings))
    assert answer.token_logprobs and all(x <= 0 for x in answer.token_logprobs)


def test_nonsense_token_counts_are_counted_here_and_marked_estimated():
    """10^30 prompt tokens overflowed SQLite's INTEGER when stored (a traceback); −50 was stored as is. They are
    replaced by the tokens counted from the request and the answer (4 characters a token for a model without a
    known tokenizer), marked as estimated: a spend counted as 0 would let a budget pass unseen."""
    from causalplan.llm.tokens import ESTIMATE

    with fake_server("usage-nonsense") as srv:
        answer = stack(srv.url).generate(REQ)
    assert answer.text == DEFAULT_ANSWER and answer.usage_estimated
    assert answer.prompt_tokens == ESTIMATE.count(REQ.messages) > 0
    assert answer.completion_tokens == ESTIMATE.count_text(DEFAULT_ANSWER) == round(len(DEFAULT_ANSWER) / 4)


def test_a_missing_usage_is_counted_and_marked_estimated():
    with fake_server("no-usage") as srv:
        answer = stack(srv.url).generate(REQ)
    assert answer.usage_estimated and answer.completion_tokens == round(len(DEFAULT_ANSWER) / 4)
    with fake_server("ok") as srv:
        answer = stack(srv.url).generate(REQ)
    assert not answer.usage_estimated


def test_an_api_key_the_server_echoes_in_its_answer_is_masked(tmp_path):
    """The text is what gets parsed, cached, stored and reported: the key must not be in it."""
    cache = ResponseCache(tmp_path / "cache.sqlite")
    with fake_server("echo-key") as srv:
        backend = CachedBackend(stack(srv.url), cache)
        answer = backend.generate(REQ)
    assert KEY not in answer.text and "Bearer ***" in answer.text
    assert KEY.encode() not in (tmp_path / "cache.sqlite").read_bytes()


def test_an_answer_is_masked_only_where_it_holds_a_registered_secret():
    """The patterns of redact() would rewrite ordinary answers ("bearer bracket", "key": "Lightbulb")."""
    text = '{"reasoning": "Remove the bearer bracket; auth = Battery", "key": "Lightbulb"}'
    with fake_server("ok", answer=text) as srv:
        assert stack(srv.url).generate(REQ).text == text


def test_an_answer_past_the_limit_is_cut_there():
    """A server that ignores max_tokens sent 2 MB; each episode stored ~20 MB of trajectory."""
    from causalplan.limits import MAX_ANSWER_CHARS

    with fake_server("huge-answer") as srv:
        answer = stack(srv.url).generate(REQ)
    assert len(answer.text) == MAX_ANSWER_CHARS and answer.finish_reason == "length"
