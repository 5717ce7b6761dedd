"""Reading YAML input files with errors that name the file and the line."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml

from causalplan.errors import CausalplanError


def read_yaml_mapping(path: Path, error: type[CausalplanError], expected: str) -> dict[str, Any]:
    """The YAML mapping in ``path``; unreadable, invalid or non-mapping content raises ``error``.

    ``expected`` completes "must be a YAML mapping with ..." in the message.
    """
    source = str(path)
    try:
        raw = yaml.safe_load(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise error(f"{source}: cannot read the file ({exc.strerror})") from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        at = f"line {mark.line + 1}" if mark is not None else "YAML"
        raise error(f"{source}: {at}: not valid YAML ({getattr(exc, 'problem', exc)})") from None
    if not isinstance(raw, dict):
        raise error(f"{source}: the file must be a YAML mapping with {expected}")
    return raw
