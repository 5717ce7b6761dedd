"""The suite's closing lines name each group of skipped tests, how many, why and what installs it."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from skip_summary import group_of, summary_lines

HERE = Path(__file__).resolve().parent


def test_reasons_fall_into_the_groups_of_the_machine() -> None:
    assert group_of("no PostgreSQL server for the tests: no initdb on PATH")[0] == "PostgreSQL store"
    assert group_of("chromium and chromium-driver are not installed (apt-get install chromium chromium-driver)")[0] == "browser"
    assert group_of("could not import 'llama_cpp': No module named 'llama_cpp'")[0] == "embedded model"
    assert group_of("could not import 'frobnicate': No module named 'frobnicate'")[0] == "module frobnicate"
    assert group_of("Skipped: needs mkfifo") == ("needs mkfifo", "")
    lines = summary_lines(["no PostgreSQL server for the tests: no initdb"] * 41 + ["needs mkfifo"])
    assert lines[0] == ("PostgreSQL store: 41 tests skipped — no PostgreSQL server for the tests: no initdb; install: "
                        "bash scripts/system_deps.sh (apt-get install postgresql); pip install 'causalplan[postgres]'")
    assert lines[1] == "needs mkfifo: 1 test skipped"


def test_a_run_with_skips_ends_with_one_line_per_group(tmp_path: Path) -> None:
    (tmp_path / "test_probe.py").write_text(
        "import pytest\n"
        "@pytest.mark.parametrize('i', range(3))\n"
        "def test_store(i):\n    pytest.skip('no PostgreSQL server for the tests: no initdb')\n"
        "def test_page():\n    pytest.skip('chromium is not installed (apt-get install chromium)')\n"
        "def test_ok():\n    pass\n", encoding="utf-8")
    done = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "skip_summary", "-p", "no:cacheprovider",
                           str(tmp_path / "test_probe.py")], capture_output=True, text=True, timeout=120, cwd=tmp_path,
                          env={"PYTHONPATH": str(HERE), "PATH": "/usr/bin:/bin"})
    lines = done.stdout.strip().splitlines()
    assert done.returncode == 0, done.stdout + done.stderr
    assert lines[-1].startswith("1 passed, 4 skipped")
    assert lines[-3].startswith("PostgreSQL store: 3 tests skipped — no PostgreSQL server for the tests: no initdb")
    assert lines[-2].startswith("browser: 1 test skipped — chromium is not installed")
