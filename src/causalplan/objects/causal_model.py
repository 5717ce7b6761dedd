"""Human causal models (HCM): a graph over an object's parts (paper §3.3, Fig. 3).

An edge ``a–b`` marks the pair attribute; a self-mark ``a`` (``a,a`` in the basu2025
files) marks the part attribute itself, which troubleshooting models use.
"""

from __future__ import annotations

import hashlib
from collections.abc import Iterable
from dataclasses import dataclass

from causalplan.objects.attribute import Attribute, Task


@dataclass(frozen=True)
class CausalModel:
    """A causal model of one object for one task.

    ``attributes`` is the set of state attributes the model marks: the pairs it links and
    the parts it marks on their own. Edges are kept unordered (the paper's belief is over
    unordered pairs); ``source`` says where the model came from (file and line, or "expert").
    """

    name: str
    task: Task
    attributes: frozenset[Attribute]
    source: str = ""

    def __contains__(self, attribute: object) -> bool:
        return attribute in self.attributes

    def __len__(self) -> int:
        return len(self.attributes)

    def digest(self) -> str:
        """A short digest of the attribute set: the first 12 hex digits of the SHA-256 of the sorted
        attribute labels, one per line. Models marking the same attributes share it, whatever their name."""
        text = "\n".join(sorted(a.label for a in self.attributes))
        return hashlib.sha256(text.encode()).hexdigest()[:12]

    @classmethod
    def from_attributes(
        cls, name: str, task: Task, attributes: Iterable[Attribute], source: str = ""
    ) -> CausalModel:
        return cls(name=name, task=task, attributes=frozenset(attributes), source=source)
