"""The time a grid has left, with each planner's episodes weighted by that planner's measured episode time.

A grid mixes planners whose episodes take milliseconds (greedy, random) with ones that take
minutes (an LLM, POMCP at thousands of simulations). Episodes done per second says little about
what is left when the fast ones come first: a mixed grid showed "5 s left" at 26 s of a 61 s run.
Here the work left is

    W = Σ_p  left_p · t̃_p

(``left_p`` the episodes of planner label p still to play, ``t̃_p`` the median time of p's last
:data:`WINDOW` measured episodes: a worker's first episode, which compiles code, does not weigh on the
rest), and the wall time left is W over the parallelism: the most episodes seen running at once among
the last :data:`WINDOW` measured ones (their intervals [end − elapsed, end]), and at least the executor's
``workers`` when it says how many it plays at once (the overlap seen is only a lower bound: 1 until two
measured episodes overlapped, e.g. while one slow episode is the only one measured), at most the
episodes left.
While a planner with episodes left has none measured the time left is unknown (None): the episodes
measured so far say nothing about it, and a guess from them is the "5 s left" the issue saw while the
slow planner's episodes were still to come.
"""

from __future__ import annotations

from collections import Counter, defaultdict, deque
from collections.abc import Iterable
from statistics import median

#: How many of the latest measured episodes the medians and the parallelism are taken over.
WINDOW = 50
#: Seconds by which an overlap of two measured episodes must exceed the delay with which their records arrive.
MARGIN_S = 0.05


class EtaEstimate:
    """Seconds left of a run: :meth:`played` for every finished episode, :meth:`seconds_left` for the estimate."""

    def __init__(self, planned: Iterable[str], workers: int | None = None):
        self.workers = max(1, workers or 1)  # episodes the executor plays at once (None: not known)
        self.left: Counter[str] = Counter(planned)  # planner label -> episodes still to play
        self.times: dict[str, deque[float]] = defaultdict(lambda: deque(maxlen=WINDOW))  # label -> latest episode seconds
        self.intervals: deque[tuple[float, float]] = deque(maxlen=WINDOW)  # (start, end) of the latest, in run seconds

    def played(self, label: str, elapsed_s: float, finished_at: float | None = None) -> None:
        """An episode of ``label`` finished, after ``elapsed_s`` seconds of its own (the stored ``elapsed_s``), at
        ``finished_at`` seconds of the run (None: the episodes are taken as played one after another)."""
        elapsed_s = max(float(elapsed_s), 0.0)
        if self.left[label] > 0:
            self.left[label] -= 1
        self.times[label].append(elapsed_s)
        if finished_at is None:
            finished_at = (self.intervals[-1][1] if self.intervals else 0.0) + elapsed_s
        self.intervals.append((finished_at - elapsed_s, finished_at))

    def work_left_s(self) -> float | None:
        """W: the episode seconds left (None while a planner with episodes left has none measured)."""
        if any(k > 0 and not self.times[p] for p, k in self.left.items()):
            return None
        return sum(k * median(self.times[p]) for p, k in self.left.items() if k > 0)

    def parallelism(self) -> int:
        """The most of the latest measured episodes that ran at once, at least ``workers`` (1 before any)."""
        # an end sorts before a start at the same time; each start moves MARGIN_S later (at most half the episode):
        # the ends are when the records arrived, later than the episodes ended by a varying delay, and two episodes
        # played one after the other must not look as if they overlapped
        starts = [(min(s + MARGIN_S, (s + e) / 2), 1) for s, e in self.intervals]
        events = sorted(starts + [(e, -1) for _, e in self.intervals])
        running = peak = 0
        for _, step in events:
            running += step
            peak = max(peak, running)
        return max(peak, self.workers)

    def seconds_left(self, wall_s: float | None = None) -> float | None:
        """The wall seconds left (None while unknown). ``wall_s`` is not needed: kept for callers that pass it."""
        work = self.work_left_s()
        if work is None:
            return None
        return work / min(self.parallelism(), max(sum(self.left.values()), 1))


class CostEstimate:
    """The USD a run's episodes have left to pay, each planner's weighted by its measured cost an episode:
    Σ_p left_p · c̄_p (c̄_p the mean paid USD of p's episodes played so far, cache hits costing nothing), None
    while a planner with episodes left has none played (as :class:`EtaEstimate`)."""

    def __init__(self, planned: Iterable[str]):
        self.left: Counter[str] = Counter(planned)
        self.costs: dict[str, list[float]] = defaultdict(list)

    def played(self, label: str, cost_usd: float) -> None:
        if self.left[label] > 0:
            self.left[label] -= 1
        self.costs[label].append(max(float(cost_usd), 0.0))

    def cost_left(self) -> float | None:
        if any(k > 0 and not self.costs[p] for p, k in self.left.items()):
            return None
        return sum(k * sum(self.costs[p]) / len(self.costs[p]) for p, k in self.left.items() if k > 0)
