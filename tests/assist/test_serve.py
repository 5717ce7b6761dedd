"""`causalplan serve` over HTTP, with Starlette's TestClient: every route, a whole session, bad uploads,
escaping, sessions shared with the terminal, and a slow planner step not blocking other sessions."""

from __future__ import annotations

import asyncio
import html
import json
import re
import threading
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pytest

pytest.importorskip("starlette")
pytest.importorskip("httpx")
import httpx
from serve_helpers import settled
from starlette.testclient import TestClient
from typer.testing import CliRunner

from causalplan.assist import AssistStore
from causalplan.assist.web import create_app
from causalplan.cli import app as cli
from causalplan.objects import load_object
from causalplan.planners.base import Decision
from causalplan.planners.registry import register_planner
from causalplan.pomdp.problem import Problem, StepOutcome

WALL = load_object("wall_lamp")
BONUS = WALL.n_pairs + WALL.n_parts
HERE = Path(__file__).parent


def _text(page: str, ident: str) -> str:
    m = re.search(rf'id="{ident}"[^>]*>(.*?)</', page, re.S)
    assert m, f"no #{ident} in the page"
    return html.unescape(m.group(1)).strip()


def _revision(page: str) -> str:
    m = re.search(r'name="revision" value="(\d+)"', page)
    assert m
    return m.group(1)


def _step(page: str) -> str:
    m = re.search(r'name="step" value="(\d+)"', page)
    return m.group(1) if m else ""


def _start(client: TestClient, **fields: str) -> httpx.Response:
    data = {"object": "wall_lamp", "task": "troubleshooting", "planner": "greedy", "seed": "1", **fields}
    return settled(client, client.post("/sessions", data=data))


def _answer(client: TestClient, page: httpx.Response, key: str, **extra: str) -> httpx.Response:
    path = page.url.path.split("?")[0]
    data = {"answer": key, "revision": _revision(page.text), "step": _step(page.text), **extra}
    return settled(client, client.post(f"{path}/answer", data=data))


def test_index_offers_the_catalogue_and_the_planners(client: TestClient) -> None:
    page = client.get("/")
    assert page.status_code == 200 and page.headers["content-type"].startswith("text/html")
    assert 'value="wall_lamp"' in page.text and 'value="bicycle"' in page.text
    assert '<option value="llm+hcm"' in page.text and 'value="oracle"' not in page.text
    assert 'type="file" name="object_file"' in page.text
    assert client.get("/healthz").text == "ok"


def test_a_whole_wall_lamp_session_to_success(client: TestClient, store: Path) -> None:
    page = _start(client)
    assert page.status_code == 200 and page.url.path == "/sessions/1"
    assert _text(page.text, "suggestion") == "Replace the Lightbulb."
    assert "Why: The causal model rates it the most likely cause left" in page.text
    assert "It has the highest belief left (0.90)." in _text(page.text, "explain")  # the paper's terms: in the details
    bars = re.findall(r'class="bar"><span class="label">([^<]+)</span>', page.text)
    assert len(bars) == 8 and bars[:3] == ["Lightbulb", "Lightbulb–Cord joint", "Cord"]  # the step's cause leads its tie
    values = [int(v) for v in re.findall(r'<span class="value">(\d+) %</span>', page.text)]
    assert values[:3] == [26, 26, 26] and sum(values) <= 100  # the 10 fault locations, normalised; a tie is a tie
    widths = [float(w) for w in re.findall(r'class="fill" style="display:block;width:(\d+)%"', page.text)]
    assert widths == values  # each bar is drawn to its share of 100 %, not scaled to the top cause
    for button in ("Worked", "Did not work", "Skip (not now)"):
        assert f">{button}<kbd>" in page.text
    assert ">Undo<kbd>" not in page.text  # nothing to undo yet
    page = _answer(client, page, "n")
    assert _text(page.text, "suggestion") == "Replace the Cord." and ">Undo<kbd>" in page.text
    page = _answer(client, page, "s")
    page = _answer(client, page, "u")  # the skip taken back
    assert _text(page.text, "suggestion") == "Replace the Cord."
    page = _answer(client, page, "n")
    page = _answer(client, page, "n")
    page = _answer(client, page, "y")
    assert page.status_code == 200
    assert _text(page.text, "result") == "Solved in 4 steps: the fault was the Backplate."
    assert page.text.count("Solved in 4 steps") == 1 + ("Solved in 4 steps" in _text(page.text, "explain"))
    assert 'id="likely"' not in page.text  # no bars for the causes that were not the fault
    assert re.findall(r"<tr><td class=\"num\">(\d+)</td>", page.text) == ["1", "2", "3", "4"]
    assert f"causalplan assist --resume 1 --store {store}" in html.unescape(page.text)
    row = AssistStore(store).session(1)
    assert (row.status, row.steps, row.reward) == ("solved", 4, BONUS - 3)
    index = client.get("/")
    assert 'href="/sessions/1"' in index.text and "solved" in index.text


def test_an_outdated_page_does_not_answer_twice(client: TestClient, store: Path) -> None:
    page = _start(client)
    stale = _revision(page.text)
    _answer(client, page, "n")
    again = settled(client, client.post("/sessions/1/answer", data={"answer": "y", "revision": stale}))  # another tab
    assert again.status_code == 200 and "changed elsewhere" in again.text
    twice = settled(client, client.post("/sessions/1/answer", data={"answer": "n", "revision": stale, "step": "1"}))
    assert twice.status_code == 200 and "That answer was sent already" in twice.text  # a double click
    assert len(AssistStore(store).steps(1)) == 1
    assert _text(twice.text, "suggestion") == "Replace the Cord."


def test_the_page_answers_at_once_and_shows_a_working_state_until_the_step_is_ready(store: Path) -> None:
    register_planner("waiting", WaitingPlanner)
    GATE.clear()
    ENTERED.clear()
    client = TestClient(create_app(str(store)), base_url="http://127.0.0.1")
    created = client.post("/sessions", data={"object": "wall_lamp", "task": "troubleshooting", "planner": "waiting",
                                             "seed": "0"})
    assert ENTERED.wait(30)  # the session is stored; its first step is being planned
    created = client.get(created.url.path)  # the start's page: now the session's
    assert created.status_code == 200 and created.url.path == "/sessions/1" and 'id="working"' in created.text
    assert "Planning step 1" in created.text and 'id="suggestion"' not in created.text
    state = client.get("/sessions/1/state").json()
    assert state["working"] is True and state["what"] == "Planning step 1" and state["elapsed"] >= 0
    again = client.get("/sessions/1")  # a reload while it works: the same job, not a second one
    assert 'id="working"' in again.text
    GATE.set()
    page = settled(client, again)
    assert _text(page.text, "suggestion").startswith(("Connect", "Replace", "Inspect"))
    assert client.get("/sessions/1/state").json() == {"working": False}


def test_the_page_speaks_plainly_and_keeps_the_papers_terms_in_the_details(store: Path) -> None:
    client = TestClient(create_app(str(store), files=[HERE]), base_url="http://127.0.0.1")
    page = _start(client, planner="llm+hcm", llm=f"scripted:{HERE / 'wall_lamp_answers.json'}")
    for _ in range(2):
        shown = re.sub(r"<details.*?</details>|<script>.*?</script>|<[^>]+>", " ", page.text, flags=re.S)
        words = set(re.findall(r"[a-z]+", html.unescape(shown).lower()))
        assert not words & {"case", "attribute", "attributes", "belief", "reward"}, words & {"case", "belief"}
        assert "(case " in _text(page.text, "explain")
        page = _answer(client, page, "n")


def test_a_missing_page_is_a_page_with_a_way_back(client: TestClient) -> None:
    for path in ("/nope", "/sessions/abc", "/sessions/1/nothing"):
        page = client.get(path)
        assert page.status_code == 404 and 'id="back" href="/"' in page.text and "no such page" in page.text, path
    page = client.get("/sessions/99")
    assert page.status_code == 404 and "no session 99" in page.text and 'id="back" href="/"' in page.text


def test_a_causal_model_typo_gets_the_clis_error(client: TestClient) -> None:
    page = _start(client, causal_model="expret")
    assert page.status_code == 400
    message = _text(page.text, "error")
    assert message.startswith("wall_lamp: no troubleshooting causal model named 'expret' (did you mean 'expert'?); "
                              "use one of expert, none")  # the start page gave no "did you mean"
    assert "reads no file" not in message
    cli_line = CliRunner().invoke(cli, ["run", "--object", "wall_lamp", "--task", "troubleshooting", "--planner",
                                        "greedy", "--causal-model", "expret"]).output
    assert cli_line.strip() == f"error: {message}"  # the CLI's own line, word for word


def test_assembly_done_asks_to_confirm_while_connections_are_expected(client: TestClient, store: Path) -> None:
    page = _start(client, task="assembly", seed="0")
    page = _answer(client, page, "n")
    asked = _answer(client, page, "d")
    assert "The causal model still expects 1 more connection" in _text(asked.text, "confirm")
    assert AssistStore(store).session(1).steps == 1  # nothing answered yet
    done = _answer(client, asked, "d", confirm="yes")
    assert "You said it was complete; the causal model expected more, not made: " in _text(done.text, "result")
    assert AssistStore(store).session(1).status == "solved"


def test_bad_requests(client: TestClient) -> None:
    _start(client)
    assert client.get("/sessions/99").status_code == 404
    assert "no session 99" in client.get("/sessions/99").text
    bad = client.post("/sessions/1/answer", data={"answer": "<b>x</b>", "revision": "0"})
    assert bad.status_code == 400 and "&lt;b&gt;" in bad.text and "<b>x" not in bad.text
    cross = client.post("/sessions/1/answer", data={"answer": "n"}, headers={"origin": "http://evil.example"})
    assert cross.status_code == 403
    oracle = _start(client, planner="oracle")
    assert oracle.status_code == 400 and "needs the hidden ground truth" in _text(oracle.text, "error")
    unknown = _start(client, object="nope")
    assert unknown.status_code == 400 and "unknown object" in _text(unknown.text, "error")


def test_a_bad_object_upload_gives_the_clis_error(client: TestClient) -> None:
    bad = (HERE / "my_lamp.yaml").read_text(encoding="utf-8").replace("Plug: {function: Take electricity from the wall}", "")
    page = client.post("/sessions", data={"task": "troubleshooting", "planner": "greedy"},
                       files={"object_file": ("lamp.yaml", bad.encode(), "application/x-yaml")})
    assert page.status_code == 400
    message = _text(page.text, "error")
    assert message.startswith("lamp.yaml: ") and "unknown part 'Plug'" in message
    assert "/tmp" not in message
    binary = client.post("/sessions", data={"task": "troubleshooting"}, files={"object_file": ("x.yaml", b"\xff\xfe\x00")})
    assert binary.status_code == 400 and "not UTF-8" in _text(binary.text, "error")
    not_yaml = client.post("/sessions", data={"task": "troubleshooting"}, files={"object_file": ("x.yaml", b"a: [1,\n")})
    assert not_yaml.status_code == 400 and "not valid YAML" in _text(not_yaml.text, "error")


def test_an_uploaded_object_and_a_script_part_name_come_out_escaped(client: TestClient) -> None:
    evil = "<script>alert(1)</script>"
    text = (HERE / "my_lamp.yaml").read_text(encoding="utf-8").replace("Bulb", evil)
    page = client.post("/sessions", data={"task": "troubleshooting", "planner": "greedy", "seed": "0"},
                       files={"object_file": ("evil.yaml", text.encode(), "application/x-yaml")})
    page = settled(client, page)
    assert page.status_code == 200, page.text
    assert evil not in page.text
    assert html.escape(evil) in page.text or html.escape(evil, quote=False) in page.text
    assert page.text.count("<script>") == 1  # the page's own few lines
    while "id=\"suggestion\"" in page.text:
        page = _answer(client, page, "n")
    assert evil not in page.text and "alert(1)" in html.unescape(page.text)


def test_a_terminal_session_continues_in_the_browser_and_back(client: TestClient, store: Path) -> None:
    result = CliRunner().invoke(cli, ["assist", "--object", "wall_lamp", "--task", "troubleshooting", "--planner", "greedy",
                                      "--seed", "1", "--store", str(store), "--answers", "n"])
    assert result.exit_code == 0, result.output
    page = settled(client, client.get("/sessions/1"))
    assert _text(page.text, "suggestion") == "Replace the Cord."  # the one the terminal showed last
    page = _answer(client, page, "n")
    assert re.findall(r"<tr><td class=\"num\">(\d+)</td>", page.text) == ["1", "2"]
    result = CliRunner().invoke(cli, ["assist", "--resume", "1", "--store", str(store), "--answers", "n"])
    assert result.exit_code == 0 and "Step 4 · Try this" in result.output
    page = settled(client, client.get("/sessions/1"))  # the browser sees what the terminal answered
    assert re.findall(r"<tr><td class=\"num\">(\d+)</td>", page.text) == ["1", "2", "3"]
    assert _text(page.text, "suggestion") == "Replace the Backplate."


# ----- a slow planner step does not hold up other sessions --------------------------------------------------
GATE = threading.Event()
ENTERED = threading.Event()


class _WaitingPolicy:
    def __init__(self, problem: Problem):
        self.problem = problem

    def decide(self, history: Sequence[Any]) -> Decision:
        ENTERED.set()
        assert GATE.wait(30), "the gate was never opened"
        return Decision(self.problem.actions[len(history)])

    def observe(self, decision: Decision, outcome: StepOutcome) -> None:
        pass


class WaitingPlanner:
    """A planner whose step waits for the test (a slow LLM call)."""

    name = "waiting"

    def start(self, problem: Problem, rng: np.random.Generator) -> _WaitingPolicy:
        return _WaitingPolicy(problem)

    def settings(self) -> dict[str, Any]:
        return {}


def test_a_slow_step_does_not_block_other_sessions(store: Path) -> None:
    register_planner("waiting", WaitingPlanner)
    GATE.clear()
    ENTERED.clear()
    app = create_app(str(store))

    async def scenario() -> tuple[str, str]:
        transport = httpx.ASGITransport(app=app)
        async with httpx.AsyncClient(transport=transport, base_url="http://localhost:8000", follow_redirects=True) as client:
            form = {"object": "wall_lamp", "task": "troubleshooting", "seed": "0"}
            slow_created = await client.post("/sessions", data={**form, "planner": "waiting"})
            fast_created = await client.post("/sessions", data={**form, "planner": "greedy"})
            await asyncio.to_thread(ENTERED.wait, 30)
            slow = await client.get(slow_created.url.path)  # answered at once: its planner waits
            fast = await client.get(fast_created.url.path)  # served meanwhile
            for _ in range(3000):  # its step is planned meanwhile, too
                if 'id="working"' not in fast.text:
                    break
                await asyncio.sleep(0.02)
                fast = await client.get(fast.url.path)
            GATE.set()
            return slow.text, fast.text

    slow_page, fast_page = asyncio.run(scenario())
    assert 'id="working"' in slow_page and 'id="suggestion"' in fast_page


def test_serve_binds_to_loopback_by_default(store: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import socket

    import uvicorn

    seen: dict[str, Any] = {}

    def run(self: uvicorn.Server, sockets: list[socket.socket]) -> None:
        seen.update(app=self.config.app, address=sockets[0].getsockname())
        for sock in sockets:
            sock.close()

    monkeypatch.setattr(uvicorn.Server, "run", run)
    from causalplan.cli import assist_cmd

    listen = assist_cmd._listen  # the --host 0.0.0.0 runs below bind loopback: no test listens beyond it
    monkeypatch.setattr(assist_cmd, "_listen", lambda host, port: listen("127.0.0.1", port))
    result = CliRunner().invoke(cli, ["serve", "--store", str(store), "--port", "0"])
    assert result.exit_code == 0, result.output
    host, port = seen["address"]
    assert host == "127.0.0.1" and port > 0 and f"open http://127.0.0.1:{port}/" in result.output
    assert TestClient(seen["app"], base_url="http://127.0.0.1").get("/healthz").text == "ok"
    assert TestClient(seen["app"], base_url="http://evil.example").get("/healthz").status_code == 400
    result = CliRunner().invoke(cli, ["serve", "--store", str(store), "--host", "0.0.0.0", "--port", "0"])
    assert result.exit_code == 0 and "warning: serving on 0.0.0.0" in result.output
    assert TestClient(seen["app"], base_url="http://192.0.2.7:8000").get("/healthz").text == "ok"  # every interface
    result = CliRunner().invoke(cli, ["serve", "--store", str(store), "--host", "0.0.0.0", "--port", "0",
                                      "--allow-host", "lab-pc.local"])
    assert result.exit_code == 0, result.output
    assert TestClient(seen["app"], base_url="http://lab-pc.local:8000").get("/healthz").text == "ok"
    assert TestClient(seen["app"], base_url="http://evil.example:8000").get("/healthz").status_code == 400


def test_serve_on_a_port_in_use_is_a_one_line_error(store: Path) -> None:
    import socket

    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen(1)
        port = taken.getsockname()[1]
        result = CliRunner().invoke(cli, ["serve", "--store", str(store), "--port", str(port)])
    assert result.exit_code == 2 and "Traceback" not in result.output
    assert f"--host 127.0.0.1 --port {port}: cannot listen there (Address already in use)" in result.output
    result = CliRunner().invoke(cli, ["serve", "--store", str(store), "--files", str(store.parent / "nope")])
    assert result.exit_code == 2 and "--files" in result.output and "not a folder" in result.output


# ----- starting a session: at once, in the background ------------------------------------------------------
BUILD_GATE = threading.Event()
BUILDING = threading.Event()


class SlowToBuild:
    """Greedy whose construction waits for the test (a planner that takes long to build: a model to load)."""

    name = "slow-to-build"

    def __init__(self, **options: Any) -> None:
        from causalplan.planners.greedy import GreedyPlanner

        BUILDING.set()
        assert BUILD_GATE.wait(30), "the build gate was never opened"
        self.inner = GreedyPlanner(**options)

    def start(self, problem: Problem, rng: np.random.Generator) -> Any:
        return self.inner.start(problem, rng)

    def settings(self) -> dict[str, Any]:
        return self.inner.settings()


def _form_token(page: str) -> str:
    m = re.search(r'name="start" value="([^"]+)"', page)
    assert m, "no start token in the form"
    return m.group(1)


def test_start_answers_at_once_shows_what_it_does_and_a_second_click_is_the_same_start(store: Path) -> None:
    """Before, the Start POST answered only once the planner was built (1.1–1.7 s; with ``llm:SPEC`` the
    causal model was elicited inside the request). Now it answers while the planner is still being built."""
    from causalplan.planners.options import GreedyOptions

    register_planner("slow-to-build", SlowToBuild, options=GreedyOptions)
    BUILD_GATE.clear()
    BUILDING.clear()
    client = TestClient(create_app(str(store)), base_url="http://127.0.0.1")
    try:
        token = _form_token(client.get("/").text)
        assert _form_token(client.get("/").text) != token  # one token a rendering of the form
        form = {"object": "wall_lamp", "task": "troubleshooting", "planner": "slow-to-build", "seed": "1", "start": token}
        posted = client.post("/sessions", data=form, follow_redirects=False)
        assert posted.status_code == 303 and posted.headers["location"] == f"/starts/{token}"
        assert BUILDING.wait(30) and not BUILD_GATE.is_set()  # answered while the planner is being built
        page = client.get(f"/starts/{token}")
        assert page.status_code == 200 and 'id="working"' in page.text and "New session" in page.text
        assert _text(page.text, "what") == "Loading the slow-to-build planner"
        state = client.get(f"/starts/{token}/state").json()
        assert state["working"] is True and state["what"] == "Loading the slow-to-build planner" and state["elapsed"] >= 0
        again = client.post("/sessions", data=form, follow_redirects=False)  # a double click: the same start
        assert again.status_code == 303 and again.headers["location"] == f"/starts/{token}"
        assert 'id="working"' in client.get(f"/starts/{token}").text  # a reload: the same working page
        assert AssistStore(store).sessions() == []
    finally:
        BUILD_GATE.set()
    page = settled(client, client.get(f"/starts/{token}"))
    assert page.url.path == "/sessions/1" and _text(page.text, "suggestion") == "Replace the Lightbulb."
    assert client.get(f"/starts/{token}/state").json() == {"working": False, "next": "/sessions/1"}
    late = client.post("/sessions", data=form)  # the form sent again after it was done: still one session
    assert late.url.path == "/sessions/1"
    assert [r.id for r in AssistStore(store).sessions()] == [1]
    other = settled(client, client.post("/sessions", data={**form, "planner": "greedy",
                                                           "start": _form_token(client.get("/").text)}))
    assert other.url.path == "/sessions/2"  # a new rendering of the form: a new session


def test_a_start_that_fails_shows_its_one_line_error_with_the_form(tmp_path: Path, store: Path) -> None:
    """A causal model that cannot be built (``llm:SPEC`` with an LLM that fails, a file that is gone) fails
    in the background: the start's page is the form again with the one-line error; a reload shows the same,
    starting nothing."""
    empty = tmp_path / "empty.json"
    empty.write_text("[]", encoding="utf-8")
    client = TestClient(create_app(str(store), files=[tmp_path]), base_url="http://127.0.0.1")
    base = {"object": "wall_lamp", "task": "troubleshooting", "planner": "greedy", "seed": "1"}
    for spec, code, message in [
        (f"llm:scripted:{empty}", 502, "scripted backend 'empty.json': no answer for step 1"),
        (f"llm:scripted:{tmp_path / 'gone.json'}", 400, "no such file"),
    ]:
        token = _form_token(client.get("/").text)
        page = settled(client, client.post("/sessions", data={**base, "causal_model": spec, "start": token}))
        assert page.url.path == f"/starts/{token}" and page.status_code == code, page.text
        error = _text(page.text, "error")
        assert message in error and "\n" not in error and "Traceback" not in page.text
        assert 'id="new-session"' in page.text and f'value="{html.escape(spec)}"' in page.text  # the form, as sent
        assert _form_token(page.text) != token  # its Start is a new start
        reload = client.get(f"/starts/{token}")
        assert reload.status_code == code and _text(reload.text, "error") == error
        assert client.get(f"/starts/{token}/state").json() == {"working": False, "next": f"/starts/{token}"}
    assert AssistStore(store).sessions() == []
    unknown = client.get("/starts/" + "x" * 24)
    assert unknown.status_code == 404 and 'id="back"' in unknown.text
    forged = client.post("/sessions", data={**base, "start": "<script>"})
    assert forged.status_code == 400 and "start token" in _text(forged.text, "error")


def test_create_session_says_what_it_does(tmp_path: Path, store: Path) -> None:
    """What the start's working page shows: building an LLM causal model first, then loading the planner."""
    from causalplan.assist.start import create_session

    script = tmp_path / "model.json"
    script.write_text(json.dumps(['{"edges": []}']), encoding="utf-8")
    said: list[str] = []
    create_session(AssistStore(store), "wall_lamp", "troubleshooting", "greedy", {}, f"llm:scripted:{script}", 1,
                   say=said.append)
    assert said == [f"Building the causal model (asking the LLM scripted:{script})", "Loading the greedy planner"]
    said.clear()
    create_session(AssistStore(store), "wall_lamp", "troubleshooting", "greedy", {}, "expert", 1, say=said.append)
    assert said == ["Loading the greedy planner"]
