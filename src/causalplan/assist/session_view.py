"""What the assistant's words read of a session (:class:`~causalplan.assist.session.AssistSession`), named as a
protocol: :mod:`causalplan.assist.explain` and :mod:`causalplan.assist.why` need nothing of the session's module,
which imports them (no import circle)."""

from __future__ import annotations

from typing import TYPE_CHECKING, Protocol

if TYPE_CHECKING:
    from causalplan.assist.store import SessionRow, StoredStep
    from causalplan.objects import CausalModel, ObjectModel, Task
    from causalplan.planners.record import EpisodeRecord
    from causalplan.pomdp.belief import FactoredBelief
    from causalplan.pomdp.problem import Problem


class SessionView(Protocol):
    """What the words read of a session (see the module docstring)."""

    row: SessionRow
    obj: ObjectModel
    task: Task
    hcm: CausalModel
    problem: Problem
    found: list[str]
    skipped: list[str]
    steps: list[StoredStep]
    n_answered: int
    deferred: dict[str, float]  # skipped, to be offered again: label -> belief when skipped
    set_aside: dict[str, float]  # skipped twice: label -> belief when skipped

    @property
    def status(self) -> str: ...
    @property
    def belief(self) -> FactoredBelief | None: ...
    def chances(self) -> list[tuple[str, float]]: ...
    def skip_marks(self) -> dict[str, str]: ...
    def top_belief(self, n: int = ...) -> list[tuple[str, float]]: ...
    def expected_left(self) -> list[str]: ...
    def record(self) -> EpisodeRecord: ...
