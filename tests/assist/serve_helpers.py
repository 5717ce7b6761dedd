"""Helpers of the web app's tests: wait out the working page (the planner works in the background), the
app served on a free port, and a planner whose steps (or start) wait for the test."""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from causalplan.planners.base import Decision
from causalplan.planners.greedy import GreedyPlanner
from causalplan.pomdp.problem import Problem, StepOutcome

#: Seconds a test waits for a planned step (a scripted planner takes milliseconds; this is for a busy machine).
WAIT_S = 60


def settled(client: Any, page: Any) -> Any:
    """``page``, or, if it is the working page, the session's page once the planner is done."""
    deadline = time.monotonic() + WAIT_S
    while 'id="working"' in page.text:
        assert time.monotonic() < deadline, "the planner never finished"
        path = page.url.path
        if not client.get(f"{path}/state").json()["working"]:
            page = client.get(path)
        else:
            time.sleep(0.02)
    return page


def started(client: Any, response: Any) -> Any:
    """``response`` (a POST /sessions not followed), once the start it redirected to, if any, is finished:
    the session is created in the background, so the store has it only then."""
    location = response.headers.get("location", "") if response.status_code == 303 else ""
    if location.startswith("/starts/"):
        deadline = time.monotonic() + WAIT_S
        while client.get(f"{location}/state").json()["working"]:
            assert time.monotonic() < deadline, "the session was never started"
            time.sleep(0.02)
    return response


# ----- a real server, and a planner whose steps (or start) wait for the test ------------------------------

@contextmanager
def serving(store: Path, **app_options: Any) -> Iterator[str]:
    """``causalplan serve``'s app (and its HTTP server's configuration: the limits, the request deadlines)
    on 127.0.0.1, on a free port, in a thread: its URL."""
    with server(store, **app_options) as (url, _):
        yield url


@contextmanager
def server(store: Path, **app_options: Any) -> Iterator[tuple[str, Any]]:
    """:func:`serving`'s URL and its ``uvicorn.Server`` (its connections and requests: ``server_state``)."""
    import uvicorn

    from causalplan.assist.serving import ServeLimits, server_config
    from causalplan.assist.web import create_app

    limits = app_options.setdefault("limits", ServeLimits())
    config = server_config(create_app(str(store), **app_options), limits, host="127.0.0.1", port=0, lifespan="off")
    srv = uvicorn.Server(config)
    thread = threading.Thread(target=srv.run, daemon=True)
    thread.start()
    deadline = time.monotonic() + 30
    while not srv.started:
        assert thread.is_alive() and time.monotonic() < deadline, "the server did not start"
        time.sleep(0.05)
    try:
        yield f"http://127.0.0.1:{srv.servers[0].sockets[0].getsockname()[1]}", srv
    finally:
        srv.should_exit = True
        thread.join(10)


#: Open: the gated planner plans at once; cleared, its next step waits (a slow LLM call the test controls).
GATE = threading.Event()
GATE.set()
#: Open: the gated planner starts at once; cleared, starting a session with it waits (a slow start).
START_GATE = threading.Event()
START_GATE.set()


class _GatedPolicy:
    def __init__(self, inner: Any):
        self.inner = inner
        self.belief = inner.belief

    def decide(self, history: Sequence[Any]) -> Decision:
        assert GATE.wait(60), "the gate was never opened"
        decision: Decision = self.inner.decide(history)
        return decision

    def observe(self, decision: Decision, outcome: StepOutcome) -> None:
        self.inner.observe(decision, outcome)


class GatedGreedy:
    """Greedy, whose steps wait while :data:`GATE` is closed (and its start while :data:`START_GATE` is)."""

    name = "gated-greedy"

    def __init__(self, **options: Any) -> None:
        self.inner = GreedyPlanner(**options)

    def start(self, problem: Problem, rng: Any) -> _GatedPolicy:
        assert START_GATE.wait(60), "the start gate was never opened"
        return _GatedPolicy(self.inner.start(problem, rng))

    def settings(self) -> dict[str, Any]:
        return self.inner.settings()


@contextmanager
def held(gate: threading.Event) -> Iterator[None]:
    """``gate`` closed while the block runs (the planner's step, or its start, waits), open again after it."""
    gate.clear()
    try:
        yield
    finally:
        gate.set()
