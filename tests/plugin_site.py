"""Installing plugins for a test: a temporary dist-info on ``sys.path`` (what ``pip install`` writes, without pip).

:func:`install_example` reads an example package's ``pyproject.toml`` (name, version, entry points) and
writes its ``*.dist-info`` into ``site``; the caller puts ``site`` and the package's ``src`` on
``sys.path`` (spawned worker processes inherit it) and calls the registries' ``rescan()``.
"""

from __future__ import annotations

import json
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples" / "plugins"


def add_dist(site: Path, name: str, version: str, entry_points: dict[str, dict[str, str]], *,
             editable: bool = False) -> Path:
    """A ``NAME-VERSION.dist-info`` in ``site`` declaring ``entry_points`` ({group: {name: "module:attr"}});
    ``editable``: with the ``direct_url.json`` that ``pip install -e`` writes (PEP 610)."""
    dist = site / f"{name.replace('-', '_')}-{version}.dist-info"
    dist.mkdir(parents=True, exist_ok=True)
    (dist / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {name}\nVersion: {version}\n", encoding="utf-8")
    if editable:
        (dist / "direct_url.json").write_text(json.dumps({"url": site.as_uri(), "dir_info": {"editable": True}}),
                                              encoding="utf-8")
    lines = []
    for group, eps in entry_points.items():
        lines.append(f"[{group}]")
        lines += [f"{k} = {v}" for k, v in eps.items()]
    (dist / "entry_points.txt").write_text("\n".join(lines) + "\n", encoding="utf-8")
    return dist


def install_example(site: Path, example: str) -> Path:
    """Write the dist-info of ``examples/plugins/EXAMPLE`` into ``site``; the folder to put on sys.path (its src)."""
    folder = EXAMPLES / example
    project = tomllib.loads((folder / "pyproject.toml").read_text(encoding="utf-8"))["project"]
    add_dist(site, project["name"], project["version"], project.get("entry-points", {}))
    return folder / "src"
