"""Shared fixtures. The authors' data is read from ../shared/basu2025 (never copied here)."""

from __future__ import annotations

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared"
BASU2025 = SHARED / "basu2025"


@pytest.fixture(scope="session")
def basu2025_dir() -> Path:
    if not BASU2025.is_dir():
        pytest.skip(f"the authors' data is not beside the project ({BASU2025})")
    return BASU2025
