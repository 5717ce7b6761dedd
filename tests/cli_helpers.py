"""Assertions the command-line tests share (this folder is on sys.path: pytest puts a rootdir conftest's folder there)."""

from __future__ import annotations

from typing import Any


def one_error(result: Any, *fragments: str) -> str:
    """A CliRunner result that is exit status 2 and one ``error:`` line on stderr holding every fragment."""
    assert result.exit_code == 2, (result.stdout, result.stderr)
    assert "Traceback" not in result.output and "Traceback" not in result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), result.stderr
    for fragment in fragments:
        assert fragment in lines[0], lines[0]
    return lines[0]
