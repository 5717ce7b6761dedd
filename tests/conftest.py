"""Shared fixtures. The authors' data is read from ../shared/basu2025, or from what `causalplan data get basu2025`
fetched (never copied here)."""

from __future__ import annotations

import atexit
import contextlib
import os
import shutil
import socket
import subprocess
import sys
import tempfile
import time
import urllib.request
from collections.abc import Iterator
from pathlib import Path

import pytest

from authors_data import authors_data
from pg_helpers import PgServer, find_server
from skip_summary import pytest_terminal_summary  # noqa: F401  (the closing lines: one per group of skipped tests)

# A Ray instance started by a test binds to loopback only (Ray reads this when imported;
# without it Ray uses the machine's interface address).
os.environ.setdefault("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")

# Evaluated prompts the embedded model keeps (llm/backends/_prefix.py) go to a folder of this session,
# not the user's cache (subprocesses of the tests inherit it).
if "CAUSALPLAN_KV_STATES" not in os.environ:
    os.environ["CAUSALPLAN_KV_STATES"] = tempfile.mkdtemp(prefix="causalplan-kv-")
    atexit.register(shutil.rmtree, os.environ["CAUSALPLAN_KV_STATES"], True)

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared"


BASU2025 = authors_data(SHARED)
# Data sets a test fetches (causalplan data get) go to a folder of this session, never the user's data folder.
if "CAUSALPLAN_DATA_DIR" not in os.environ:
    os.environ["CAUSALPLAN_DATA_DIR"] = tempfile.mkdtemp(prefix="causalplan-data-")
    atexit.register(shutil.rmtree, os.environ["CAUSALPLAN_DATA_DIR"], True)


@pytest.fixture(scope="session")
def basu2025_dir() -> Path:
    if not BASU2025.is_dir():
        pytest.skip(f"the authors' data is not here (not beside the project: {BASU2025}, not fetched)")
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


def _default_model_path() -> Path:
    from causalplan.llm.backends.embedded import default_model_path

    return default_model_path()


def _free_port() -> int:
    with contextlib.closing(socket.socket(socket.AF_INET, socket.SOCK_STREAM)) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.fixture(scope="session")
def llama_server(tmp_path_factory) -> Iterator[str]:
    """``python -m llama_cpp.server`` with the embedded model (alias ``smollm2``) on 127.0.0.1, for the session:
    its base URL."""
    pytest.importorskip("uvicorn")
    port = _free_port()
    cmd = [
        sys.executable,
        "-m",
        "llama_cpp.server",
        "--model",
        str(_default_model_path()),
        "--model_alias",
        "smollm2",
        "--host",
        "127.0.0.1",
        "--port",
        str(port),
        "--n_ctx",
        "4096",
        "--n_threads",
        "1",
    ]
    # The server's log is long (model metadata): a file, not a pipe that would fill and block it.
    log = tmp_path_factory.mktemp("llama_server") / "server.log"
    out = log.open("w")
    proc = subprocess.Popen(cmd, stdout=out, stderr=subprocess.STDOUT, text=True)
    base = f"http://127.0.0.1:{port}/v1"
    try:
        deadline = time.monotonic() + 120
        while True:
            if proc.poll() is not None:
                pytest.fail(f"llama_cpp.server exited with {proc.returncode}: {log.read_text()[-2000:]}")
            try:
                with urllib.request.urlopen(f"{base}/models", timeout=2) as r:
                    if r.status == 200:
                        break
            except OSError:
                pass
            if time.monotonic() > deadline:
                pytest.fail("llama_cpp.server did not start within 120 s")
            time.sleep(0.5)
        yield base
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=15)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        out.close()


