"""Print the distributions an extra of pyproject.toml needs that this Python lacks (exit 1 if any).

    .venv/bin/python scripts/missing_extras.py dev

Reads the extra from pyproject.toml (the one declaration), follows ``causalplan[...]``
self-references and, one level deep, the extras of other packages (``llama-cpp-python[server]``),
and checks only that each distribution is installed, not its version: a cheap test of whether
``scripts/setup.sh EXTRA`` has been run. Standard library only.
"""

from __future__ import annotations

import re
import sys
import tomllib
from importlib import metadata
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _name(requirement: str) -> str:
    match = re.match(r"\s*([A-Za-z0-9][A-Za-z0-9._-]*)", requirement)
    if not match:
        raise ValueError(f"not a requirement: {requirement!r}")
    return re.sub(r"[-_.]+", "-", match.group(1)).lower()


def _extras(requirement: str) -> set[str]:
    found = re.match(r"[^\[;]*\[([^\]]*)\]", requirement)
    return {e.strip() for e in found.group(1).split(",") if e.strip()} if found else set()


def requirements(extra: str, project: dict) -> dict[str, set[str]]:
    """Distribution name → the extras of it wanted, for the project installed with ``extra``."""
    name = project["name"]
    optional = project.get("optional-dependencies", {})
    out: dict[str, set[str]] = {name: set()}
    for req in project.get("dependencies", []):
        out.setdefault(_name(req), set()).update(_extras(req))
    todo, seen = [extra], set()
    while todo:
        current = todo.pop()
        if current in seen:
            continue
        seen.add(current)
        for req in optional.get(current, []):
            if _name(req) == name:
                todo.extend(_extras(req))
            else:
                out.setdefault(_name(req), set()).update(_extras(req))
    return out


def _installed(dist: str) -> bool:
    try:
        metadata.distribution(dist)
    except metadata.PackageNotFoundError:
        return False
    return True


def missing(extra: str, project: dict | None = None) -> list[str]:
    """The distributions (and their extras' distributions) ``extra`` needs that are not installed."""
    if project is None:
        project = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["project"]
    absent: list[str] = []
    for dist, extras in sorted(requirements(extra, project).items()):
        if not _installed(dist):
            absent.append(dist)
            continue
        for req in metadata.requires(dist) or []:
            marker = re.search(r"""extra\s*==\s*["']([^"']+)["']""", req)
            if marker and marker.group(1) in extras and not _installed(_name(req)):
                absent.append(f"{_name(req)} (for {dist}[{marker.group(1)}])")
    return absent


if __name__ == "__main__":
    absent = missing(sys.argv[1] if len(sys.argv) > 1 else "dev")
    if absent:
        print("missing: " + ", ".join(absent))
    sys.exit(1 if absent else 0)
