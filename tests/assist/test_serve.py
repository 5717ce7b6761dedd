"""`causalplan serve` over HTTP, with Starlette's TestClient: every route, a whole session, bad uploads,
escaping, sessions shared with the terminal, and a slow planner step not blocking other sessions."""

from __future__ import annotations

import asyncio
import html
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


def _start(client: TestClient, **fields: str) -> httpx.Response:
    data = {"object": "wall_lamp", "task": "troubleshooting", "planner": "greedy", "seed": "1", **fields}
    return client.post("/sessions", data=data)


def _answer(client: TestClient, page: httpx.Response, key: str) -> httpx.Response:
    path = page.url.path.split("?")[0]
    return client.post(f"{path}/answer", data={"answer": key, "revision": _revision(page.text)})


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
    assert "It has the highest belief left (0.90)." in page.text
    bars = re.findall(r'class="bar"><span class="label" title="([^"]+)"', page.text)
    assert len(bars) == 8 and bars[0] in {"Lightbulb-Cord", "Lightbulb", "Cord"}
    for button in ("Worked", "Did not work", "Skip (cannot do it)"):
        assert f">{button}</button>" in page.text
    assert ">Undo</button>" not in page.text  # nothing to undo yet
    page = _answer(client, page, "n")
    assert _text(page.text, "suggestion") == "Replace the Cord." and ">Undo</button>" in page.text
    page = _answer(client, page, "s")
    page = _answer(client, page, "u")  # the skip taken back
    assert _text(page.text, "suggestion") == "Replace the Cord."
    page = _answer(client, page, "n")
    page = _answer(client, page, "n")
    page = _answer(client, page, "y")
    assert page.status_code == 200
    assert _text(page.text, "result") == f"Solved in 4 steps: the fault was Backplate. Reward {BONUS - 3} / {BONUS} (70.0 %)."
    assert re.findall(r"<tr><td class=\"num\">(\d+)</td>", page.text) == ["1", "2", "3", "4"]
    row = AssistStore(store).session(1)
    assert (row.status, row.steps, row.reward) == ("solved", 4, BONUS - 3)
    index = client.get("/")
    assert 'href="/sessions/1"' in index.text and "solved" in index.text


def test_an_outdated_page_does_not_answer_twice(client: TestClient, store: Path) -> None:
    page = _start(client)
    stale = _revision(page.text)
    _answer(client, page, "n")
    again = client.post("/sessions/1/answer", data={"answer": "n", "revision": stale})  # a double click, the back button
    assert again.status_code == 200 and "changed elsewhere" in again.text
    assert len(AssistStore(store).steps(1)) == 1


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
    page = client.get("/sessions/1")
    assert _text(page.text, "suggestion") == "Replace the Cord."  # the one the terminal showed last
    page = _answer(client, page, "n")
    assert re.findall(r"<tr><td class=\"num\">(\d+)</td>", page.text) == ["1", "2"]
    result = CliRunner().invoke(cli, ["assist", "--resume", "1", "--store", str(store), "--answers", "n"])
    assert result.exit_code == 0 and "Step 4 · Try this" in result.output
    page = client.get("/sessions/1")  # the browser sees what the terminal answered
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

    async def scenario() -> tuple[int, str, int]:
        transport = httpx.ASGITransport(app=app)
        async with httpx.AsyncClient(transport=transport, base_url="http://localhost:8000") as client:
            form = {"object": "wall_lamp", "task": "troubleshooting", "seed": "0"}
            slow_created = await client.post("/sessions", data={**form, "planner": "waiting"})
            fast_created = await client.post("/sessions", data={**form, "planner": "greedy"})
            slow = asyncio.create_task(client.get(slow_created.headers["location"]))  # waits in its planner step
            await asyncio.to_thread(ENTERED.wait, 30)
            fast = await client.get(fast_created.headers["location"])  # served meanwhile
            done_first = slow.done()
            GATE.set()
            slow_page = await slow
            return fast.status_code, str(done_first), slow_page.status_code

    fast_code, slow_done_first, slow_code = asyncio.run(scenario())
    assert fast_code == 200 and slow_done_first == "False" and slow_code == 200


def test_serve_binds_to_loopback_by_default(store: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import socket

    import uvicorn

    seen: dict[str, Any] = {}

    def run(self: uvicorn.Server, sockets: list[socket.socket]) -> None:
        seen.update(app=self.config.app, address=sockets[0].getsockname())
        for sock in sockets:
            sock.close()

    monkeypatch.setattr(uvicorn.Server, "run", run)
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
