"""`causalplan serve` against hostile requests: the server's files, other hosts (DNS rebinding), numbers
SQLite cannot hold, non-ASCII digits, answers without the page's revision, other content types, huge
bodies, a read-only store and a failing LLM backend. Each is a 4xx/5xx page naming the problem; the
store keeps what it held."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

pytest.importorskip("starlette")
pytest.importorskip("httpx")
from serve_helpers import settled, started
from starlette.testclient import TestClient

from causalplan.assist import AssistStore
from causalplan.assist.web import check_form_files, create_app
from causalplan.errors import ConfigError

HERE = Path(__file__).parent
ANSWERS = HERE / "wall_lamp_answers.json"
HUGE = "9" * 30


def _start(client: TestClient, **fields: str):  # type: ignore[no-untyped-def]
    data = {"object": "wall_lamp", "task": "troubleshooting", "planner": "greedy", "seed": "1", **fields}
    return started(client, client.post("/sessions", data=data, follow_redirects=False))


@pytest.mark.parametrize("field, value", [
    ("causal_model", "/etc/passwd:1"),
    ("causal_model", "/etc/passwd"),
    ("causal_model", "../../../../etc/hostname"),
    ("causal_model", "/no/such/file.txt:1"),  # refused alike: the form cannot tell which files exist
    ("causal_model", "pyproject.toml"),  # in the server's working folder (the tests run from the checkout)
    ("causal_model", "Makefile:3"),  # no slash, no extension, no such file: refused alike
    ("causal_model", "~nosuchuser/x.txt"),  # a RuntimeError in expanduser: was a 500
    ("llm", "scripted:~nosuchuser/x.json"),
    ("causal_model", "llm:scripted:/etc/passwd"),
    ("llm", "scripted:/etc/passwd"),
    ("llm", "gguf:/etc/passwd"),
    ("llm", "/etc/model.gguf"),
])
def test_the_form_reads_no_file_of_the_server(client: TestClient, store: Path, field: str, value: str) -> None:
    fields = {"planner": "llm+hcm"} if field == "llm" else {}
    page = _start(client, **fields, **{field: value})
    assert page.status_code == 400
    assert "this web app reads no file of the server" in page.text and "--files DIR" in page.text
    assert "root:" not in page.text and "is not of the form" not in page.text  # nothing of the file shown
    assert AssistStore(store).sessions() == []


def test_files_in_an_allowed_folder_are_read(store: Path) -> None:
    app = TestClient(create_app(str(store), files=[HERE]), base_url="http://127.0.0.1")
    page = _start(app, planner="llm+hcm", llm=f"scripted:{ANSWERS}")
    assert page.status_code == 303, page.text
    outside = _start(app, planner="llm+hcm", llm=f"scripted:{HERE}/../../README.md")  # .. leaves the folder
    assert outside.status_code == 400 and f"reads the files in {HERE}" in outside.text


def test_check_form_files_leaves_names_alone() -> None:
    for causal_model in ("expert", "none", "crowd#3", "crowd", "aggregate", "llm:smollm2"):
        check_form_files("", causal_model, [])
    check_form_files("", "mine.v2", [], attached={"mine.v2"})  # a model the object file attaches
    check_form_files("openai:gpt-4o", "expert", [])
    with pytest.raises(ConfigError, match="reads no file"):
        check_form_files("", "my_models/lamp.txt:2", [])


def test_another_host_name_is_refused(client: TestClient) -> None:
    """A DNS-rebinding page reaches 127.0.0.1 under its own name: the Host header gives it away."""
    for host in ("attacker.example:8000", "attacker.example", "127.0.0.1.nip.io:80", ""):
        page = client.get("/healthz", headers={"host": host})
        assert page.status_code == 400 and "is not served here" in page.text, host
    post = client.post("/sessions", data={"object": "wall_lamp", "task": "troubleshooting"},
                       headers={"host": "attacker.example:8000", "origin": "http://attacker.example:8000"})
    assert post.status_code == 400
    for host in ("127.0.0.1:8000", "localhost", "LOCALHOST:1", "[::1]:8000"):
        assert client.get("/healthz", headers={"host": host}).text == "ok", host


def test_numbers_sqlite_cannot_hold_and_non_ascii_digits(client: TestClient, store: Path) -> None:
    for seed in (HUGE, str(2**63), "²", "١٢", "-1", "1.5"):
        page = _start(client, seed=seed)
        assert page.status_code == 400 and "is not a whole number from 0 to" in page.text, seed
    assert _start(client, seed=str(2**63 - 1)).status_code == 303
    assert client.get(f"/sessions/{HUGE}").status_code == 404
    answer = client.post(f"/sessions/{HUGE}/answer", data={"answer": "n", "revision": "0"})
    assert answer.status_code == 404 and "no session" in answer.text
    assert client.post("/sessions/1/answer", data={"answer": "n", "revision": "²"}).status_code == 400
    assert AssistStore(store).steps(1) == []


def test_an_answer_needs_the_pages_revision(client: TestClient, store: Path) -> None:
    """Without it a double submit would answer twice, and an answer could go to a suggestion nobody saw."""
    assert _start(client).status_code == 303
    client.get("/sessions/1")
    for revision in (None, "", "abc", "-1", "1.0", " 1 x"):
        data = {"answer": "n"} if revision is None else {"answer": "n", "revision": revision}
        page = client.post("/sessions/1/answer", data=data, follow_redirects=False)
        assert page.status_code == 400 and "revision" in page.text and "reload" in page.text, revision
    assert AssistStore(store).steps(1) == []


def test_other_content_types_and_huge_bodies(client: TestClient, store: Path) -> None:
    page = client.post("/sessions", content=json.dumps({"object": "wall_lamp"}), headers={"content-type": "application/json"})
    assert page.status_code == 415 and "send the page&#39;s form" in page.text
    page = client.post("/sessions/1/answer", content="answer=n", headers={"content-type": "text/plain"})
    assert page.status_code == 415
    big = client.post("/sessions", content=b"x", headers={"content-type": "multipart/form-data; boundary=x",
                                                           "content-length": str(50 * 1024 * 1024)})
    assert big.status_code == 413
    assert AssistStore(store).sessions() == []


def test_a_read_only_store_is_a_503_and_keeps_its_sessions(store: Path) -> None:
    """A store that opens but cannot be written (file mode, immutable file, read-only mount; opened here
    with SQLite's mode=ro, which holds for root too, who ignores file modes)."""
    _start(TestClient(create_app(str(store)), base_url="http://127.0.0.1"))
    url = f"sqlite:///file:{store}?mode=ro&uri=true"
    client = TestClient(create_app(url), base_url="http://127.0.0.1")
    assert client.get("/sessions/1").status_code in (200, 503)  # showing a pending suggestion may need a write
    page = client.post("/sessions/1/answer", data={"answer": "n", "revision": "1"})
    assert page.status_code == 503 and "cannot be written" in page.text, page.text
    assert AssistStore(store).steps(1) == []


def test_a_failing_backend_is_a_502_naming_it(store: Path, tmp_path: Path) -> None:
    (tmp_path / "empty.json").write_text("[]", encoding="utf-8")  # a scripted LLM with no answer
    client = TestClient(create_app(str(store), files=[tmp_path]), base_url="http://127.0.0.1")
    created = _start(client, planner="llm", llm=f"scripted:{tmp_path / 'empty.json'}")
    assert created.status_code == 303, created.text
    page = settled(client, client.get(created.headers["location"]))  # planned in the background, then shown
    assert page.status_code == 502 and "scripted" in page.text.lower()


def test_a_chunked_body_past_the_limit_is_refused_as_it_arrives(client: TestClient, store: Path) -> None:
    """No Content-Length to check first: the bytes are counted as they come (Starlette spooled them all)."""
    from causalplan.assist.web import MAX_BODY_BYTES

    def chunks():  # type: ignore[no-untyped-def]
        for _ in range(MAX_BODY_BYTES // 65536 + 2):
            yield b"x" * 65536

    page = client.post("/sessions", content=chunks(), headers={"content-type": "multipart/form-data; boundary=x"})
    assert page.status_code == 413
    assert AssistStore(store).sessions() == []


def test_a_symlink_in_an_allowed_folder_does_not_lead_out_of_it(store: Path, tmp_path: Path) -> None:
    allowed = tmp_path / "allowed"
    allowed.mkdir()
    (allowed / "answers.json").symlink_to("/etc/passwd")
    app = TestClient(create_app(str(store), files=[allowed]), base_url="http://127.0.0.1")
    page = _start(app, planner="llm+hcm", llm=f"scripted:{allowed / 'answers.json'}")
    assert page.status_code == 400 and f"reads the files in {allowed}" in page.text and "root:" not in page.text
    page = _start(app, causal_model=f"{allowed / 'answers.json'}:1")
    assert page.status_code == 400 and "root:" not in page.text
    assert AssistStore(store).sessions() == []
