"""Actions of the two POMDPs, and the invalid answers a planner (an LLM) may give instead."""

from __future__ import annotations

from dataclasses import dataclass

from causalplan.objects.attribute import Attribute

CONNECT = "Connect"
INSPECT = "Inspect_and_correct_if_necessary"
REPLACE = "Replace"
VERBS = (CONNECT, INSPECT, REPLACE)


@dataclass(frozen=True)
class Action:
    """``Connect(a, b)``, ``Inspect_and_correct_if_necessary(a, b)`` or ``Replace(a)``.

    Each valid action acts on exactly one attribute: its parts.
    """

    verb: str
    parts: tuple[str, ...]

    @property
    def attribute(self) -> Attribute:
        return Attribute(self.parts)

    def __str__(self) -> str:
        return f"{self.verb}({', '.join(self.parts)})"


@dataclass(frozen=True)
class InvalidAction:
    """An answer that names no action of the task: it costs a step and observes failure.

    ``reason`` is the answer's class: ``unparseable``, ``empty``, ``hallucinated-part``, ``wrong-arity``,
    ``wrong-verb`` or ``truncated`` (:class:`~causalplan.llm.parsing.FailureClass`).
    (A *repeat* is a valid action on an attribute already acted on; the environment
    recognises it.)
    """

    reason: str
    detail: str = ""

    @property
    def attribute(self) -> None:
        return None

    def __str__(self) -> str:
        return f"Invalid[{self.reason}]({self.detail})"


AnyAction = Action | InvalidAction
