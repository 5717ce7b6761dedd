"""Shared fixtures. The authors' data is read from ../shared/basu2025 (never copied here)."""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path

import pytest

from pg_helpers import PgServer, find_server

# A Ray instance started by a test binds to loopback only (Ray reads this when imported;
# without it Ray uses the machine's interface address).
os.environ.setdefault("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")

# Evaluated prompts the embedded model keeps (llm/backends/_prefix.py) go to a folder of this session,
# not the user's cache (subprocesses of the tests inherit it).
if "CAUSALPLAN_KV_STATES" not in os.environ:
    import atexit
    import shutil
    import tempfile

    os.environ["CAUSALPLAN_KV_STATES"] = tempfile.mkdtemp(prefix="causalplan-kv-")
    atexit.register(shutil.rmtree, os.environ["CAUSALPLAN_KV_STATES"], True)

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared"
BASU2025 = SHARED / "basu2025"


@pytest.fixture(scope="session")
def basu2025_dir() -> Path:
    if not BASU2025.is_dir():
        pytest.skip(f"the authors' data is not beside the project ({BASU2025})")
    return BASU2025


@pytest.fixture(scope="session", autouse=True)
def _models_closed_before_exit() -> Iterator[None]:
    """The llama.cpp models the tests loaded are freed while llama-cpp-python still can: left to the
    interpreter's exit, ``Llama.__del__`` runs after its module is torn down and prints a traceback."""
    yield
    import gc
    import sys

    embedded = sys.modules.get("causalplan.llm.backends.embedded")
    if embedded is not None:
        for llama in list(embedded._INSTANCES.values()):
            llama.close()
        embedded._INSTANCES.clear()
    gc.collect()


@pytest.fixture(autouse=True)
def _registries_restored() -> Iterator[None]:
    """Planners and backends a test registers (or installs on sys.path) do not outlive it."""
    from causalplan.plugins import registries_restored

    with registries_restored():
        yield


@pytest.fixture(scope="session")
def pg_server() -> Iterator[PgServer]:
    """A throw-away PostgreSQL cluster for the whole session (a unix socket only, stopped at the end);
    the tests that need it are skipped, with the reason, where none can be started."""
    server = find_server()
    if isinstance(server, str):
        pytest.skip(f"no PostgreSQL server for the tests: {server}")
    try:
        server.init()
        server.start()
    except Exception as exc:
        server.remove()
        pytest.skip(f"no PostgreSQL server for the tests: {exc}")
    try:
        assert server.listen_addresses() == "", "the test server must not listen on any TCP address"
        yield server
    finally:
        server.remove()


@pytest.fixture
def pg_url(pg_server: PgServer) -> str:
    """The SQLAlchemy URL of a new, empty PostgreSQL database (with a password in it)."""
    pg_server.ensure_running()  # a fault test before may have left it stopped
    return pg_server.create_database()


@pytest.fixture(params=["sqlite", "postgresql"])
def store_url(request: pytest.FixtureRequest, tmp_path: Path) -> str:
    """A new results store, once as a SQLite file and once as a PostgreSQL database."""
    if request.param == "sqlite":
        return str(tmp_path / "store.sqlite")
    return str(request.getfixturevalue("pg_url"))
