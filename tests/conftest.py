"""Shared fixtures. The authors' data is read from ../shared/basu2025 (never copied here)."""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path

import pytest

# A Ray instance started by a test binds to loopback only (Ray reads this when imported;
# without it Ray uses the machine's interface address).
os.environ.setdefault("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared"
BASU2025 = SHARED / "basu2025"


@pytest.fixture(scope="session")
def basu2025_dir() -> Path:
    if not BASU2025.is_dir():
        pytest.skip(f"the authors' data is not beside the project ({BASU2025})")
    return BASU2025


@pytest.fixture(autouse=True)
def _registries_restored() -> Iterator[None]:
    """Planners and backends a test registers (or installs on sys.path) do not outlive it."""
    from causalplan.plugins import registries_restored

    with registries_restored():
        yield
