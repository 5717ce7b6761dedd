"""Fixtures for the report tests: one stored experiment shared by the module."""

from __future__ import annotations

from pathlib import Path

import pytest
from report_helpers import make_store


@pytest.fixture(scope="session")
def report_store(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return make_store(tmp_path_factory.mktemp("report-store"))
