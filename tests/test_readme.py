"""The README's library example runs (so it cannot rot) and its commands name what exists."""

from __future__ import annotations

import re
from pathlib import Path

README = Path(__file__).resolve().parents[1] / "README.md"


def python_blocks() -> list[str]:
    return re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)


def test_library_example_runs(capsys) -> None:
    (block,) = python_blocks()
    exec(compile(block, str(README), "exec"), {})
    out = capsys.readouterr().out.split()
    assert out[:2] == ["1", "10"] and out[2] == "100"


def test_readme_opens_with_setup_and_test_commands() -> None:
    head = README.read_text().split("## Library example")[0]
    assert "bash scripts/setup.sh" in head and "bash scripts/test.sh" in head
    ci = (README.parent / ".ci" / "run").read_text()
    assert "scripts/test.sh" in ci


def test_readme_says_how_to_get_chromium_and_ci_installs_it() -> None:
    head = README.read_text().split("## Library example")[0]
    assert "apt-get install chromium" in head
    ci = (README.parent / ".ci" / "run").read_text()
    assert "apt-get install" in ci and "chromium" in ci
