"""One pass over an experiment's episodes, one row at a time: everything the report sums over all of them.

The report of a store of a million episodes does not hold its rows: it reads them once, streamed in key order
(:meth:`~causalplan.experiments.store.Store.stream_episodes`, the columns of :data:`ROW_COLUMNS`, no steps), and
adds each to the accumulators of its tables — the cells and their sums (:class:`~causalplan.report.tables.Cells`),
the rewards of the compared planners (:class:`~causalplan.report.tables.Pairs`), the scaling points, which grid
axes vary, the fault locations played, the provenance's versions — and keeps the keys of the episodes it reads
again with their steps: the LLM episodes (failure and spend tables) and the first of the decision log (at most
``max_log_episodes`` + 1). The assistant's sessions (a list of rows) go through the same pass.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Iterable, Mapping
from typing import Any

from causalplan.planners.registry import planners as registered_planners
from causalplan.report.scaling import Scaling
from causalplan.report.tables import AxesSeen, Cells, Pairs, fed, is_llm_hcm_row, is_llm_row

#: The columns of an episode row the report reads for every episode: all but the steps and the initial belief,
#: and the timing and bookkeeping columns no table shows.
ROW_COLUMNS = (
    "episode_key", "object", "task", "planner", "planner_label", "fault", "run_index", "steps", "terminal",
    "reward_pct", "basu_reward_pct", "max_reward", "basu_max_reward", "prompt_tokens", "completion_tokens",
    "planner_settings", "provenance", "causal_model", "axes",
)

#: Distinct provenance values looked at once each (beyond it, every row's is looked at: slower, as right).
_PROVENANCES = 4096


class Scan:
    """The accumulators of one pass (module docstring); :meth:`add` each episode row in key order.

    ``pair_labels``: the planner labels of the paired comparisons (only their rewards are kept);
    ``max_log_episodes``: how many episodes the decision log shows at most."""

    def __init__(self, pair_labels: Iterable[str], max_log_episodes: int) -> None:
        self.n = 0
        self.labels: set[str] = set()
        self.tasks: set[str] = set()
        self.cells = Cells()
        self.pairs = Pairs(pair_labels)
        self.scaling = Scaling()
        self.axes = AxesSeen()
        self.faults: dict[tuple[str, str], set[str]] = defaultdict(set)  # (task, object) -> fault locations played
        self.llm_keys: list[str] = []  # the LLM episodes, read again with their steps
        self.hybrid: set[str] = set()  # the axis planners of LLM planners with an HCM (their α × β figures)
        self.first_provenance: dict[str, Any] | None = None
        self.versions: set[tuple[Any, Any]] = set()  # (git commit, source hash) of every episode
        self.plugins: dict[str, set[str]] = {}  # plugin distribution -> versions
        self.keys: list[str] = []  # the first max_log_episodes + 1 keys
        self.first_runs: list[str] = []  # the first max_log_episodes + 1 keys of run 0
        self._max_log = max_log_episodes
        self._known = registered_planners()
        self._provenances: dict[int, Any] = {}  # id -> a provenance looked at (the stream shares equal ones)

    def add(self, row: Mapping[str, Any]) -> None:
        self.n += 1
        self.labels.add(row["planner_label"])
        self.tasks.add(row["task"])
        self.cells.add(row)
        self.pairs.add(row)
        self.scaling.add(row)
        self.axes.add(row)
        if row["fault"]:
            self.faults[(row["task"], row["object"])].add(str(row["fault"]))
        key = row["episode_key"]
        if is_llm_row(row, self._known):
            self.llm_keys.append(key)
            if is_llm_hcm_row(row, self._known):
                self.hybrid.add(str((row.get("axes") or {}).get("planner")))
        if len(self.keys) <= self._max_log:
            self.keys.append(key)
        if row["run_index"] == 0 and len(self.first_runs) <= self._max_log:
            self.first_runs.append(key)
        self._provenance(row["provenance"])

    def _provenance(self, provenance: dict[str, Any]) -> None:
        if self.first_provenance is None:
            self.first_provenance = provenance
        if id(provenance) in self._provenances:
            return
        if len(self._provenances) < _PROVENANCES:
            self._provenances[id(provenance)] = provenance  # kept: its id stays its own
        self.versions.add((provenance.get("git_commit"), provenance.get("source_sha256")))
        for dist in provenance.get("plugins") or []:
            if isinstance(dist, dict):
                self.plugins.setdefault(str(dist.get("name")), set()).add(str(dist.get("version")))


def scan(rows: Iterable[Mapping[str, Any]], pair_labels: Iterable[str], max_log_episodes: int) -> Scan:
    """:class:`Scan` of ``rows`` (in key order)."""
    return fed(Scan(pair_labels, max_log_episodes), rows)
