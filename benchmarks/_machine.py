"""What several benchmarks share: the machine's load (as ``uptime`` prints it, or on one line), and the tests' fake
LLM server.

A benchmark run as ``python benchmarks/NAME.py`` finds this module beside it; one loaded from its path (a test)
puts this folder on ``sys.path`` first, as the benchmarks that use it do.
"""

from __future__ import annotations

import importlib.util
import os
import subprocess
import sys
from pathlib import Path
from types import ModuleType

ROOT = Path(__file__).resolve().parents[1]


def uptime() -> str:
    """``uptime``'s line (the time, the load averages), or the load averages where there is no ``uptime``."""
    try:
        return subprocess.run(["uptime"], capture_output=True, text=True, timeout=10).stdout.strip()
    except OSError:
        return f"load average {os.getloadavg()}"


def load_average() -> str:
    """The load averages (1, 5, 15 min) and the cores, on one line: every figure of a benchmark moves with them."""
    one, five, fifteen = os.getloadavg()
    return f"load average {one:.2f}, {five:.2f}, {fifteen:.2f} on {os.cpu_count()} cores"


def fake_server_module() -> ModuleType:
    """``tests/llm/fake_server.py``, the fault-injecting OpenAI-compatible server, imported as ``fake_server``."""
    if "fake_server" in sys.modules:
        return sys.modules["fake_server"]
    path = ROOT / "tests" / "llm" / "fake_server.py"
    spec = importlib.util.spec_from_file_location("fake_server", path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules["fake_server"] = module
    spec.loader.exec_module(module)
    return module
