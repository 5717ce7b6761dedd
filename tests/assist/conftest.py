"""Fixtures of the web app's tests: a store path, and a client that names a host the app serves."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest


@pytest.fixture
def store(tmp_path: Path) -> Path:
    return tmp_path / "assist.sqlite"


@pytest.fixture
def client(store: Path) -> Any:
    """Starlette's TestClient on the app, as http://127.0.0.1 (its default host name, testserver, is refused)."""
    pytest.importorskip("starlette")
    pytest.importorskip("httpx")
    from starlette.testclient import TestClient

    from causalplan.assist.web import create_app

    return TestClient(create_app(str(store)), base_url="http://127.0.0.1")
