"""Entry-point plugins: what the planner and LLM-backend registries load from installed packages."""

from __future__ import annotations

import importlib.metadata
import logging
from collections.abc import Collection, Iterator
from typing import Any

log = logging.getLogger("causalplan")


def load_plugins(group: str, known: Collection[str], what: str) -> Iterator[tuple[importlib.metadata.EntryPoint, Any]]:
    """``(entry point, loaded object)`` for every plugin of ``group`` not already in ``known``;
    a plugin that fails to import is logged as ``what`` and skipped (it must not break the rest)."""
    for ep in importlib.metadata.entry_points(group=group):
        if ep.name in known:
            continue
        try:
            loaded = ep.load()
        except Exception as exc:
            log.warning("%s plugin %s (%s) cannot be loaded: %s", what, ep.name, ep.value, exc)
            continue
        yield ep, loaded
