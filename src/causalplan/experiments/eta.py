"""The time a grid has left, with each planner's episodes weighted by that planner's measured episode time.

A grid mixes planners whose episodes take milliseconds (greedy, random) with ones that take
minutes (an LLM, POMCP at thousands of simulations). Episodes done per second says little about
what is left when the fast ones come first: a mixed grid showed "5 s left" at 26 s of a 61 s run.
Here the work left is

    W = Σ_p  left_p · t̄_p

(``left_p`` the episodes of planner label p still to play, ``t̄_p`` the mean episode time measured for
p so far — the mean over every measured episode for a planner not measured yet), and the wall time
left is W divided by the parallelism seen so far, Σ measured episode times / wall time elapsed.
"""

from __future__ import annotations

from collections import Counter, defaultdict
from collections.abc import Iterable


class EtaEstimate:
    """Seconds left of a run: :meth:`played` for every finished episode, :meth:`seconds_left` for the estimate."""

    def __init__(self, planned: Iterable[str]):
        self.left: Counter[str] = Counter(planned)  # planner label -> episodes still to play
        self.total_s: dict[str, float] = defaultdict(float)  # planner label -> measured episode seconds
        self.count: Counter[str] = Counter()

    def played(self, label: str, elapsed_s: float) -> None:
        """An episode of ``label`` finished after ``elapsed_s`` seconds of its own (the stored ``elapsed_s``)."""
        if self.left[label] > 0:
            self.left[label] -= 1
        self.total_s[label] += max(float(elapsed_s), 0.0)
        self.count[label] += 1

    def work_left_s(self) -> float | None:
        """W: the episode seconds left (None before any episode is measured)."""
        n = sum(self.count.values())
        if n == 0:
            return None
        overall = sum(self.total_s.values()) / n
        return sum(k * (self.total_s[p] / self.count[p] if self.count[p] else overall) for p, k in self.left.items())

    def seconds_left(self, wall_s: float) -> float | None:
        """The wall seconds left after ``wall_s`` seconds of the run (None before any episode is measured)."""
        work = self.work_left_s()
        measured = sum(self.total_s.values())
        if work is None:
            return None
        if measured <= 0 or wall_s <= 0:
            return 0.0 if work <= 0 else None
        return work * wall_s / measured
