"""The README's library example runs (so it cannot rot), its two commands are what CI runs, and it stays short."""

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


def test_the_test_command_and_ci_install_the_same_system_parts() -> None:
    """Command 2 = CI: scripts/test.sh and .ci/run both run scripts/system_deps.sh, which installs PostgreSQL's
    server and Chromium with chromedriver; the README names the script and what it installs."""
    head = README.read_text().split("## Library example")[0]
    assert "scripts/system_deps.sh" in head and "apt-get install postgresql chromium chromium-driver" in head
    test_sh = (README.parent / "scripts" / "test.sh").read_text()
    ci = (README.parent / ".ci" / "run").read_text()
    deps = (README.parent / "scripts" / "system_deps.sh").read_text()
    for script in (test_sh, ci):
        assert re.search(r"^bash scripts/system_deps\.sh$", script, flags=re.M), script
    assert re.search(r"^bash scripts/test\.sh$", ci, flags=re.M)
    assert "missing+=(postgresql)" in deps and "missing+=(chromium chromium-driver)" in deps and "apt-get install" in deps


def test_readme_fits_on_two_screens() -> None:
    assert len(README.read_text().splitlines()) <= 80
