"""State attributes: the features the factored belief is defined over (paper §3.3).

For assembly every unordered pair of parts is an attribute (is it a true connection?);
for troubleshooting every pair and every part (is it the fault?).
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum


class Task(StrEnum):
    """The two tasks of the paper (§3.1)."""

    ASSEMBLY = "assembly"
    TROUBLESHOOTING = "troubleshooting"


@dataclass(frozen=True, order=True)
class Attribute:
    """A part (one name) or an unordered pair of parts (two names, in the object's part order)."""

    parts: tuple[str, ...]

    @property
    def is_pair(self) -> bool:
        return len(self.parts) == 2

    @property
    def label(self) -> str:
        """``Cord`` or ``Cord-Lightbulb``: the form used in records and on the command line."""
        return "-".join(self.parts)

    def __str__(self) -> str:
        return self.label
