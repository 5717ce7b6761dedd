"""What every executor shares: the episodes handed out (:class:`SpecSource`), what comes back
(:data:`Result`), the error an episode raises (:class:`EpisodeError`) and the :class:`Executor`
protocol; the local executor (:mod:`.executors`) and the Ray executor (:mod:`.ray_executor`) build on it."""

from __future__ import annotations

from collections import deque
from collections.abc import Callable, Iterator, Sequence
from typing import Any, Protocol, runtime_checkable

from causalplan.errors import CausalplanError
from causalplan.experiments.grid import EpisodeSpec

Result = tuple[EpisodeSpec, dict[str, Any]]


class EpisodeError(CausalplanError):
    """An episode raised; the run stops (finished episodes are kept and a rerun resumes)."""

    def __init__(self, spec: EpisodeSpec, error: BaseException):
        self.spec = spec
        self.error = error
        super().__init__(
            f"episode {spec.key} failed: {type(error).__name__}: {error} "
            "(the finished episodes are stored; rerun the same command to resume)"
        )


@runtime_checkable
class SpecSource(Protocol):
    """Episodes handed out as an executor asks for them."""

    def take(self, n: int, quota: Callable[[str], int] | None = None) -> list[EpisodeSpec]:
        """Up to ``n`` episodes to play now, at most ``quota(label)`` of each planner label (a source
        that no other run shares may ignore it); [] if none is available now (more may come later)."""
        ...

    @property
    def exhausted(self) -> bool:
        """True when no episode will come any more."""
        ...

    @property
    def shared(self) -> bool:
        """True while another live run plays the same grid (claims are then kept small, so the runs share it)."""
        ...

    def wait(self) -> None:
        """Block a little while when nothing is available and nothing is in flight."""
        ...

    def lost(self, spec: EpisodeSpec, reason: str) -> None:
        """``spec``, handed out, could not be played (its worker or node died on every try); the rest goes on."""
        ...


class ListSource:
    """The episodes of a list, in order."""

    def __init__(self, specs: Sequence[EpisodeSpec]):
        self._specs = deque(specs)
        self.lost_episodes: list[tuple[EpisodeSpec, str]] = []

    def take(self, n: int, quota: Callable[[str], int] | None = None) -> list[EpisodeSpec]:
        # no other run takes from a list: its order is kept, the quota is not needed
        return [self._specs.popleft() for _ in range(min(n, len(self._specs)))]

    @property
    def exhausted(self) -> bool:
        return not self._specs

    @property
    def shared(self) -> bool:
        return False  # no other run takes from a list

    def wait(self) -> None:
        pass

    def lost(self, spec: EpisodeSpec, reason: str) -> None:
        self.lost_episodes.append((spec, reason))


def as_source(specs: Sequence[EpisodeSpec] | SpecSource) -> SpecSource:
    return specs if isinstance(specs, SpecSource) else ListSource(specs)


#: How long executors wait before asking a source that had nothing again.
POLL_S = 0.5


class Executor(Protocol):
    def run(self, specs: Sequence[EpisodeSpec] | SpecSource) -> Iterator[Result]:
        """Play the episodes, yielding each as it finishes (in any order)."""
        ...

    def close(self) -> None: ...
