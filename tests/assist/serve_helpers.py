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
