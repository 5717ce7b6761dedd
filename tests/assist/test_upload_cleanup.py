"""Uploaded object files leave nothing on disk: a rejected upload (HTTP 400) is deleted at
once, an accepted one once it is loaded, so the web app's temporary folder holds at most the uploads being
read; the folders that servers killed earlier left behind are removed when an app starts."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import pytest

pytest.importorskip("starlette")
pytest.importorskip("httpx")
from serve_helpers import settled
from starlette.testclient import TestClient

from causalplan.assist import AssistStore
from causalplan.assist import loading as session
from causalplan.assist.web import create_app

HERE = Path(__file__).parent
GOOD = (HERE / "my_lamp.yaml").read_text(encoding="utf-8")


@pytest.fixture
def temp_root(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """A private temporary folder for this test, and a fresh per-process upload folder inside it."""
    root = tmp_path / "tmp"
    root.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(root))
    session._objects_dir.cache_clear()
    yield root
    session._objects_dir.cache_clear()


def _files(root: Path) -> list[Path]:
    return [p for p in root.rglob("*") if p.is_file()]


def test_rejected_and_accepted_uploads_leave_no_file(temp_root: Path, tmp_path: Path) -> None:
    store = tmp_path / "assist.sqlite"
    client = TestClient(create_app(str(store)), base_url="http://127.0.0.1")

    def upload(text: str):  # type: ignore[no-untyped-def]
        return client.post("/sessions", data={"task": "troubleshooting", "planner": "greedy", "seed": "1"},
                           files={"object_file": ("lamp.yaml", text.encode(), "application/x-yaml")}, follow_redirects=False)

    for bad in ("name: x\nparts: [", GOOD.replace("function:", "functionx:", 1), "x" * 900_000):
        assert upload(bad).status_code == 400
        assert _files(temp_root) == []  # deleted at once, not at exit
    assert AssistStore(store).sessions() == []
    accepted = upload(GOOD)
    assert accepted.status_code == 303
    page = settled(client, client.get(accepted.headers["location"]))  # the session is started in the background
    assert page.url.path == "/sessions/1"
    assert _files(temp_root) == []
    assert len(AssistStore(store).sessions()) == 1


def test_an_app_start_removes_what_dead_servers_left(temp_root: Path, tmp_path: Path) -> None:
    dead = temp_root / f"{session.OBJECTS_DIR_PREFIX}999999999-abcd"  # a pid no process has
    old_style = temp_root / f"{session.OBJECTS_DIR_PREFIX}k3j4h5g6"  # before the pid was in the name
    live = temp_root / f"{session.OBJECTS_DIR_PREFIX}{os.getpid()}-efgh"
    for folder in (dead, old_style, live):
        (folder / "0123456789abcdef").mkdir(parents=True)
        (folder / "0123456789abcdef" / "lamp.yaml").write_bytes(b"x" * 1024 * 1024)
    other = temp_root / "someone-else"
    other.mkdir()
    create_app(str(tmp_path / "assist.sqlite"))
    assert not dead.exists() and not old_style.exists()
    assert live.exists() and other.exists()  # a live server's folder, and what is not ours, stay
