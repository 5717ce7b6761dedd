"""Scripted backend, response cache, retry wrapper, spec resolution, OpenAI-compatible error handling."""

from __future__ import annotations

import json
import math
import sqlite3
from types import SimpleNamespace

import pytest

from causalplan.errors import BackendError, ConfigError
from causalplan.llm import (
    CachedBackend,
    GenerationSettings,
    LLMRequest,
    LLMResponse,
    Message,
    ResponseCache,
    RetryingBackend,
    ScriptedBackend,
    TransientBackendError,
    cache_key,
    resolve_backend,
)
from causalplan.llm.backends.base import LLMBackend

REQ = LLMRequest(messages=(Message(role="user", content="hi"),))


def test_scripted_enqueue_and_exhaustion():
    b = ScriptedBackend(["a"])
    b.enqueue("b")
    assert isinstance(b, LLMBackend)
    assert [b.generate(REQ).text for _ in range(2)] == ["a", "b"]
    with pytest.raises(BackendError, match="no answer left"):
        b.generate(REQ)
    assert len(b.requests) == 3


def test_scripted_from_files(tmp_path):
    (tmp_path / "list.json").write_text(json.dumps(["x", "y"]))
    (tmp_path / "lines.jsonl").write_text('"x"\n{"raw": "y", "prompt_tokens": 5}\n')
    record = {"trajectory": [{"info": {"llm": {"raw": "x", "completion_tokens": 3}}}, {"info": {}}]}
    (tmp_path / "run.json").write_text(json.dumps(record))
    assert [r.text for r in _drain(ScriptedBackend.from_file(tmp_path / "list.json"))] == ["x", "y"]
    lines = _drain(ScriptedBackend.from_file(tmp_path / "lines.jsonl"))
    assert [r.text for r in lines] == ["x", "y"] and lines[1].prompt_tokens == 5
    run = _drain(ScriptedBackend.from_file(tmp_path / "run.json"))
    assert [r.text for r in run] == ["x"] and run[0].completion_tokens == 3
    assert resolve_backend(f"scripted:{tmp_path / 'list.json'}").generate(REQ).text == "x"
    with pytest.raises(BackendError):
        ScriptedBackend.from_file(tmp_path / "missing.json")


def _drain(b: ScriptedBackend) -> list[LLMResponse]:
    """A file is a per-episode script: answer i for step i (every episode gets the whole list)."""
    script = b.script or []
    out = [b.generate(REQ.model_copy(update={"step": i})) for i in range(len(script))]
    assert b.generate(REQ).text == out[0].text  # another episode's first step: the first answer again
    with pytest.raises(BackendError, match=f"no answer for step {len(script) + 1}"):
        b.generate(REQ.model_copy(update={"step": len(script)}))
    return out


def test_scripted_replays_stored_records_by_episode(tmp_path):
    def record(index, *raws):
        return {"episode_key": f"e{index}", "trajectory": [
            {"info": {"llm": {"raw": r, "sample_index": index}}} for r in raws]}

    (tmp_path / "run.json").write_text(json.dumps([record(7, "a", "b"), record(9, "c")]))
    b = ScriptedBackend.from_file(tmp_path / "run.json")
    at = lambda index, step: b.generate(REQ.model_copy(update={"sample_index": index, "step": step})).text  # noqa: E731
    assert [at(9, 0), at(7, 1), at(7, 0)] == ["c", "b", "a"]
    with pytest.raises(BackendError, match="no recorded episode with sample index 8"):
        at(8, 0)
    (tmp_path / "clash.json").write_text(json.dumps([record(7, "a"), record(7, "z")]))
    with pytest.raises(BackendError, match="same sample index 7"):
        ScriptedBackend.from_file(tmp_path / "clash.json")


def test_cache_key_covers_every_field():
    base = cache_key("embedded", "m", REQ)
    assert cache_key("embedded", "m", REQ) == base
    assert cache_key("openai", "m", REQ) != base
    assert cache_key("embedded", "m2", REQ) != base
    assert cache_key("embedded", "m", REQ.model_copy(update={"sample_index": 1})) != base
    other = REQ.model_copy(update={"settings": GenerationSettings(temperature=0.0)})
    assert cache_key("embedded", "m", other) != base
    assert cache_key("embedded", "m", LLMRequest(messages=(Message(role="user", content="ho"),))) != base
    # the backend's identity (its server, its model file) and its declared options are in the key, apart
    # from each other; empty ones leave the key as it was (the answers of a backend without any still hit)
    assert cache_key("embedded", "m", REQ, {}, {}) == cache_key("embedded", "m", REQ, None, None) == base
    keys = {
        cache_key("embedded", "m", REQ, {"endpoint": "http://a:80"}),
        cache_key("embedded", "m", REQ, {"endpoint": "http://b:80"}),
        cache_key("embedded", "m", REQ, None, {"endpoint": "http://a:80"}),
        cache_key("embedded", "m", REQ, None, {"n_ctx": 4096}),
        cache_key("embedded", "m", REQ, None, {"n_ctx": 8192}),
        cache_key("embedded", "m", REQ, {"endpoint": "http://a:80"}, {"n_ctx": 4096}),
        base,
    }
    assert len(keys) == 7


def test_cached_backend_keys_on_its_identity_and_options(tmp_path):
    """What the cache wrapper looks up is the key over the inner backend's identity and the options it was given:
    two servers, or two values of a declared option, never share an answer."""
    cache = ResponseCache(tmp_path / "c.sqlite")

    class Served(ScriptedBackend):
        def __init__(self, text, endpoint):
            super().__init__([text] * 3, model="m")
            self.endpoint = endpoint

        @property
        def identity(self):
            return {"endpoint": self.endpoint}

    a = CachedBackend(Served("from a", "http://a:80"), cache, options={"n_ctx": 4096})
    b = CachedBackend(Served("from b", "http://b:80"), cache, options={"n_ctx": 4096})
    c = CachedBackend(Served("from c", "http://a:80"), cache, options={"n_ctx": 8192})
    assert a.key(REQ) == cache_key("scripted", "m", REQ, {"endpoint": "http://a:80"}, {"n_ctx": 4096})
    assert [x.generate(REQ).text for x in (a, b, c, a)] == ["from a", "from b", "from c", "from a"]
    assert [x.generate(REQ).cache_hit for x in (a, b, c)] == [True, True, True]
    assert len(cache) == 3


def test_cached_backend_hits_and_records(tmp_path):
    cache = ResponseCache(tmp_path / "c.sqlite")
    inner = ScriptedBackend([LLMResponse(text="a", prompt_tokens=10, completion_tokens=4, latency_s=2.0)])
    b = CachedBackend(inner, cache)
    first, second = b.generate(REQ), b.generate(REQ)
    assert (first.cache_hit, second.cache_hit) == (False, True)
    assert second.text == "a" and second.prompt_tokens == 10 and second.completion_tokens == 4
    assert (b.hits, b.misses, len(cache)) == (1, 1, 1)
    with sqlite3.connect(tmp_path / "c.sqlite") as db:
        assert db.execute("SELECT cache_hit, prompt_tokens FROM calls ORDER BY id").fetchall() == [(0, 10), (1, 10)]
        assert [r[0] for r in db.execute("SELECT name FROM _migrations")] == ["m001_responses", "m002_calls", "m003_inflight"]
    ResponseCache(tmp_path / "c.sqlite")  # reopening applies no migration twice


def test_logprobs_survive_the_cache(tmp_path):
    cache = ResponseCache(tmp_path / "c.sqlite")
    inner = ScriptedBackend([LLMResponse(text="a", token_logprobs=(math.log(0.5), math.log(1.0)))])
    b = CachedBackend(inner, cache)
    b.generate(REQ)
    assert b.generate(REQ).mean_token_probability == pytest.approx(0.75)


class Flaky:
    name, model = "flaky", "m"

    def __init__(self, failures: int, exc: Exception):
        self.failures, self.exc, self.calls = failures, exc, 0

    def generate(self, request):
        self.calls += 1
        if self.calls <= self.failures:
            raise self.exc
        return LLMResponse(text="ok")


def test_retry_backs_off_on_transient_errors():
    delays: list[float] = []
    inner = Flaky(3, TransientBackendError("429"))
    b = RetryingBackend(inner, attempts=5, base_delay_s=1.0, sleep=delays.append)
    assert b.generate(REQ).text == "ok"
    assert delays == [1.0, 2.0, 4.0] and b.name == "flaky"
    with pytest.raises(BackendError, match=r"gave up after 2 attempts.*: x") as info:
        RetryingBackend(Flaky(9, TransientBackendError("x")), attempts=2, sleep=delays.append).generate(REQ)
    assert not isinstance(info.value, TransientBackendError)  # an outer layer must not retry again


def test_no_retry_on_permanent_errors():
    inner = Flaky(1, BackendError("wrong key"))
    with pytest.raises(BackendError, match="wrong key"):
        RetryingBackend(inner, sleep=lambda s: None).generate(REQ)
    assert inner.calls == 1


def test_resolve_specs(tmp_path):
    with pytest.raises(ConfigError, match=r"unknown LLM spec 'nonsense'; use one of: smollm2, embedded"):
        resolve_backend("nonsense")
    with pytest.raises(ConfigError, match=r"option model_path=.*: no such GGUF file"):
        resolve_backend(str(tmp_path / "missing.gguf"))
    b = ScriptedBackend()
    assert resolve_backend(b) is b


def test_resolve_openai_needs_a_key(monkeypatch):
    pytest.importorskip("openai")
    monkeypatch.delenv("OPENAI_API_KEY", raising=False)
    monkeypatch.delenv("OPENAI_BASE_URL", raising=False)
    with pytest.raises(BackendError, match="OPENAI_API_KEY"):
        resolve_backend("openai:gpt-4o")
    b = resolve_backend("openai:local-model", base_url="http://127.0.0.1:1/v1")
    assert (b.name, b.model) == ("openai", "local-model")


# ----- the OpenAI-compatible backend against a fake client ---------------------------------
def _status_error(cls_name: str, status: int, message: str):
    openai = pytest.importorskip("openai")
    import httpx2

    response = httpx2.Response(status, request=httpx2.Request("POST", "http://127.0.0.1/v1/chat/completions"))
    return getattr(openai, cls_name)(message, response=response, body={"error": message})


class FakeCompletions:
    """``client.chat.completions`` with ``with_raw_response.create`` (what the backend calls)."""

    def __init__(self, script):
        self.script, self.calls = list(script), []
        self.with_raw_response = self

    def create(self, **kwargs):
        kwargs.pop("timeout", None)
        self.calls.append(kwargs)
        item = self.script.pop(0)
        if isinstance(item, Exception):
            raise item
        return SimpleNamespace(text=json.dumps(item), headers={"content-type": "application/json"})


def _completion(text="{}", logprobs=None):
    lp = {"content": [{"logprob": x} for x in logprobs]} if logprobs else None
    return {
        "model": "fake",
        "choices": [{"message": {"role": "assistant", "content": text}, "logprobs": lp, "finish_reason": "stop"}],
        "usage": {"prompt_tokens": 7, "completion_tokens": 2, "prompt_tokens_details": None},
    }


def _backend(script, **kw):
    from causalplan.llm.backends.openai_compat import OpenAICompatBackend

    completions = FakeCompletions(script)
    client = SimpleNamespace(chat=SimpleNamespace(completions=completions))
    return OpenAICompatBackend("fake", client=client, **kw), completions


SCHEMA_REQ = LLMRequest(messages=REQ.messages, settings=GenerationSettings(response_schema={"type": "object"}, logprobs=True))


def test_json_schema_rejection_falls_back_and_sticks():
    rejection = _status_error("InternalServerError", 500, "Input should be 'text' or 'json_object'")
    b, calls = _backend([rejection, _completion(logprobs=[0.0, math.log(0.5)]), _completion()])
    r = b.generate(SCHEMA_REQ)
    assert r.response_format == "json_object_schema" and r.mean_token_probability == pytest.approx(0.75)
    assert calls.calls[0]["response_format"]["type"] == "json_schema"
    assert calls.calls[1]["response_format"] == {"type": "json_object", "schema": {"type": "object"}}
    assert calls.calls[1]["logprobs"] is True
    b.generate(SCHEMA_REQ)
    assert calls.calls[2]["response_format"]["type"] == "json_object"  # no second rejection


@pytest.mark.parametrize(
    ("exc", "kind", "match"),
    [
        (("AuthenticationError", 401, "bad key"), BackendError, "API key was refused"),
        (("NotFoundError", 404, "model not found"), BackendError, "unknown model 'fake'"),
        (("RateLimitError", 429, "slow down"), TransientBackendError, "rate limited"),
        (("InternalServerError", 503, "overloaded"), TransientBackendError, "server error 503"),
        (("BadRequestError", 400, "bad messages"), BackendError, "rejected"),
    ],
)
def test_error_mapping(exc, kind, match):
    b, _ = _backend([_status_error(*exc)])
    with pytest.raises(kind, match=match) as info:
        b.generate(REQ)
    if kind is BackendError:
        assert not isinstance(info.value, TransientBackendError)


def test_reasoning_models_get_effort_not_temperature():
    b, calls = _backend([_completion()], reasoning_effort="high")
    b.generate(LLMRequest(messages=REQ.messages, settings=GenerationSettings(max_tokens=50, logprobs=True)))
    sent = calls.calls[0]
    assert sent["reasoning_effort"] == "high" and sent["max_completion_tokens"] == 50
    assert "temperature" not in sent and "logprobs" not in sent


def test_reasoning_models_are_recognised_by_name():
    from causalplan.llm.backends.openai_compat import is_reasoning_model

    assert all(is_reasoning_model(m) for m in ("o3-mini", "o4-mini", "o1", "gpt-5"))
    assert not any(is_reasoning_model(m) for m in ("gpt-4o", "smollm2", "llama-3-8b"))
    b, calls = _backend([_completion()])
    b.model = "o3-mini"
    b.generate(REQ)
    assert "temperature" not in calls.calls[0] and "reasoning_effort" not in calls.calls[0]
