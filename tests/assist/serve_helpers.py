"""Helpers of the web app's tests: wait out the working page (the planner works in the background)."""

from __future__ import annotations

import time
from typing import Any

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
