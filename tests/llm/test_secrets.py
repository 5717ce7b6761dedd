"""Secrets never leave the process: causalplan.redact, and a grid run against the fake
server with an API key and a ``user:pass@`` base URL, after which the store, the cache, the logs,
stderr and a built report hold neither."""

from __future__ import annotations

import logging
from pathlib import Path

import pytest

from causalplan.redact import normalise_endpoint, redact, redact_json, redact_url, register_secret

KEY = "sk-TESTSECRET0123456789abcdefXYZ"
PASSWORD = "hunter2pwQ"


@pytest.mark.parametrize(
    ("text", "secret"),
    [
        ("Error code: 401 - Incorrect API key provided: Bearer sk-TESTSECRET123456; check", "TESTSECRET"),
        ("Authorization: Bearer abcdefghijkl123", "abcdefghijkl123"),
        ('{"authorization": "Basic dXNlcjpwYXNz"}', "dXNlcjpwYXNz"),
        ("headers={'Authorization': 'Bearer sk-proj-abcDEF123_456'}", "abcDEF123"),
        ("POST http://user:hunter2pw@127.0.0.1:8000/v1/chat/completions", "hunter2pw"),
        ("GET https://host/v1?api_key=SECRETVAL&model=x", "SECRETVAL"),
        ("x-api-key: 12345678abc", "12345678abc"),
        ("key sk-abcdefgh1234 in prose", "abcdefgh1234"),
        ("GET https://maps.example/api?key=QUERYKEY123&q=1", "QUERYKEY123"),
        ("GET https://cdn.example/f?x=1&sig=QUERYSIG123", "QUERYSIG123"),
    ],
)
def test_redact_removes_secrets(text, secret):
    out = redact(text)
    assert secret not in out and "***" in out


def test_redact_keeps_ordinary_text():
    text = "prompt tokens 800, max_tokens=160, basic troubleshooting, Basic Troubleshooting, episode_key=abc"
    assert redact(text) == text
    # the bare words key and sig are secrets only in a query string: CLI messages about `-o key=value` stay readable
    text = "planner option 'prior' is not of the form key=value; sort key=planner, sig=3"
    assert redact(text) == text


def test_cli_option_message_is_not_masked():
    from typer.testing import CliRunner

    from causalplan.cli import app

    r = CliRunner().invoke(app, ["run", "--object", "wall_lamp", "--task", "assembly", "-o", "prior"])
    assert r.exit_code == 2 and "not of the form key=value" in r.output, r.output


def test_redact_url_and_endpoint():
    assert redact_url("https://user:pw@Example.com:443/v1/?api_key=abc&x=1") == "https://***@Example.com:443/v1/?api_key=***&x=1"
    assert redact_url(None) is None and redact_url("http://127.0.0.1:8000/v1") == "http://127.0.0.1:8000/v1"
    assert normalise_endpoint("HTTPS://user:pw@Example.com/v1/?api_key=abc#f") == "https://example.com:443/v1"
    assert normalise_endpoint("http://127.0.0.1:8000/v1/") == normalise_endpoint("http://u:p@127.0.0.1:8000/v1")


def test_redact_json_and_registered_secrets():
    value = {"base_url": "http://u:p4ss@h/v1", "api_key": "zzz", "episode_key": "abc", "nested": [{"password": "x"}], "n": 3}
    assert redact_json(value) == {"base_url": "http://***@h/v1", "api_key": "***", "episode_key": "abc",
                                  "nested": [{"password": "***"}], "n": 3}
    register_secret("a-key-without-a-known-shape")
    assert redact("the server said a-key-without-a-known-shape") == "the server said ***"
    register_secret("short")  # too short to mask safely: ignored
    assert redact("short") == "short"


# ----- the grid ----------------------------------------------------------------------------------
def _grep(root: Path, *needles: str) -> list[str]:
    """Files under ``root`` (a folder, or a file with its SQLite -wal/-shm companions) holding a needle."""
    hits = []
    files = sorted(root.parent.glob(root.name + "*")) if not root.is_dir() else sorted(p for p in root.rglob("*") if p.is_file())
    assert files, f"nothing to search at {root}"
    for path in files:
        data = path.read_bytes()
        hits += [f"{path}: {n}" for n in needles if n.encode() in data]
    return hits


def test_no_secret_in_store_cache_logs_stderr_or_report(tmp_path, monkeypatch, caplog, capfd):
    pytest.importorskip("openai")
    from fake_server import fake_server
    from typer.testing import CliRunner

    from causalplan.cli import app
    from causalplan.experiments import load_config, run_experiment
    from causalplan.report.build import build_report

    monkeypatch.setenv("OPENAI_API_KEY", KEY)
    monkeypatch.setenv("CAUSALPLAN_CACHE_DIR", str(tmp_path / "cache"))
    caplog.set_level(logging.DEBUG)  # the SDK's and httpx's debug logs too
    needles = (KEY, "TESTSECRET", PASSWORD)
    with fake_server(["server-error", "ok"]) as srv:  # one retry, so a warning names the endpoint
        url = srv.url.replace("http://", f"http://user:{PASSWORD}@")
        config = tmp_path / "secret.yaml"
        config.write_text(
            "name: secret\nobjects: [wall_lamp]\ntasks: [troubleshooting]\nruns: 1\nfaults: 2\nseed: 1\n"
            "planners:\n"
            f"  - name: llm+hcm\n    options: {{llm: 'openai:fake', base_url: '{url}'}}\n"
            f"  - name: llm\n    options: {{llm: 'openai:fake', base_url: '{url}', retries: 2}}\n"
        )
        summary = run_experiment(load_config(config), tmp_path / "s.sqlite", progress=False, workers=1)
        assert summary.played == 4
        assert any(r["headers"].get("authorization") == f"Bearer {KEY}" or "authorization" in r["headers"] for r in srv.requests)
        report = build_report(tmp_path / "s.sqlite", tmp_path / "report")
    with fake_server("unauthorized") as srv:  # a server whose 401 echoes the key
        url = srv.url.replace("http://", f"http://user:{PASSWORD}@")
        args = ["run", "--object", "wall_lamp", "--task", "troubleshooting", "--fault", "Lightbulb", "--planner", "llm",
                "--llm", "openai:fake", "--base-url", url]
        result = CliRunner().invoke(app, args)
    assert result.exit_code == 2 and "API key was refused" in result.output
    assert "warning" in caplog.text.lower() or "retry" in caplog.text  # the retry was logged...
    out, err = capfd.readouterr()
    leaks = [f"log: {n}" for n in needles if n in caplog.text] + [f"stdio: {n}" for n in needles if n in out + err]
    leaks += [f"cli: {n}" for n in needles if n in result.output]
    leaks += _grep(tmp_path / "s.sqlite", *needles) + _grep(tmp_path / "cache", *needles) + _grep(tmp_path / "report", *needles)
    assert leaks == []
    assert any(Path(p).suffix == ".html" for p in map(str, (tmp_path / "report").rglob("*"))), report
    # ...and the endpoint still shows, without its credentials
    assert "user:***" not in caplog.text and f"***@127.0.0.1:{srv.port}" in result.output
