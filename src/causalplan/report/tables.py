"""Summaries of stored episodes: per-cell means with 95 % intervals and the paired headline.

Reward % is the paper's reward as a percentage of the maximum (docs/design.md#paper-reward). A cell is
(planner, object, task); troubleshooting cells pool every fault location and run, as the
paper averages over fault locations. The average over objects gives every object the same
weight (Figs. 4 and 6); its interval is the t interval of the mean of the K object means from the
spread inside each object (Welch–Satterthwaite degrees of freedom: :func:`~causalplan.report.stats.mean_of_means_ci`),
so an average over one object has exactly its cell's interval. Where there is no interval — one
episode, or episodes that all scored the same — none is printed or drawn, and the tables say why
(``ci_missing``: ``n too small``, ``no spread``).

A paired comparison gives its bootstrap interval only from :data:`~causalplan.report.stats.MIN_PAIRS`
pairs on, and marks its signed-rank test below that; its relative improvement is given only over a
positive baseline (a change "relative" to −80 % is no improvement of anything).

An interval never leaves the possible range of reward %: [-100 · A / max, 100] for a cell (A steps
all wasted; :func:`~causalplan.pomdp.reward.lowest_reward_pct`), the mean of its objects' ranges for an
average. One that would is cut to it and marked (``ci_clipped``: the bounds cut; † on them in the tables).
"""

from __future__ import annotations

import csv
import functools
import html
import math
from array import array
from collections import defaultdict
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol, TypeVar

import numpy as np

from causalplan.objects import CATALOGUE
from causalplan.pomdp.reward import lowest_reward_pct
from causalplan.report.stats import (
    MIN_PAIRS,
    MeanCI,
    Moments,
    clip_ci,
    mean_ci,
    mean_of_means_ci,
    paired_bootstrap_ci,
    wilcoxon_signed_rank,
)

TASK_ORDER = ("assembly", "troubleshooting")


@dataclass(frozen=True)
class CellSummary:
    planner: str
    object: str
    task: str
    reward: MeanCI  # reward % (paper)
    basu_reward_pct: float
    success: float  # share of episodes reaching the terminal state
    steps: float
    tokens: float  # LLM tokens per episode
    lowest: float = -math.inf  # the lowest reward % an episode of the cell can score (the highest is 100)
    ci_clipped: str = ""  # which bounds of the t interval were cut to [lowest, 100]: low, high, low+high


@dataclass(frozen=True)
class AverageSummary:
    planner: str
    task: str
    mean: float
    low: float
    high: float
    objects: int
    episodes: int = 0
    ci_clipped: str = ""  # which bounds were cut to the possible range: low, high, low+high
    missing: str = ""  # why there is no interval (stats.TOO_FEW, stats.NO_SPREAD), "" when there is one


@dataclass(frozen=True)
class Comparison:
    treatment: str
    baseline: str
    task: str  # a task, or "all"
    pairs: int
    treatment_mean: float
    baseline_mean: float
    diff_mean: float  # percentage points, mean of paired differences
    diff_low: float
    diff_high: float
    relative_pct: float  # improvement of the object-averaged means over the baseline's, in % (NaN: baseline ≤ 0)
    wins: int
    ties: int
    losses: int
    p_value: float
    test: str
    notes: str = ""  # what the row cannot say: too few pairs, a baseline ≤ 0


def object_order(names: Sequence[str]) -> list[str]:
    known = [o for o in CATALOGUE if o in names]
    return known + sorted(set(names) - set(known))


class RewardGroup:
    """The reward % of a group of episodes, added one row at a time: its :class:`~causalplan.report.stats.Moments`
    and the lowest reward % an episode of the group could score (:meth:`ci`: the t interval cut to that range)."""

    __slots__ = ("lowest", "reward")

    def __init__(self) -> None:
        self.reward = Moments()
        self.lowest = math.inf

    def add(self, row: Mapping[str, Any]) -> None:
        self.reward.add(float(row["reward_pct"]))
        low = _lowest(row)
        if low < self.lowest:
            self.lowest = low

    def clipped(self) -> tuple[MeanCI, str]:
        return clip_ci(self.reward.ci(), self.lowest, 100.0)

    def ci(self) -> MeanCI:
        return self.clipped()[0]


class _Cell(RewardGroup):
    __slots__ = ("basu", "solved", "steps", "tokens")

    def __init__(self) -> None:
        super().__init__()
        self.basu = 0.0
        self.solved = self.steps = self.tokens = 0

    def add(self, row: Mapping[str, Any]) -> None:
        super().add(row)
        self.basu += float(row["basu_reward_pct"])
        self.solved += bool(row["terminal"])
        self.steps += int(row["steps"])
        self.tokens += int(row["prompt_tokens"]) + int(row["completion_tokens"])


class Cells:
    """The cells (planner label, object, task) of episode rows added one at a time: :meth:`summaries` are
    :func:`summarize`'s, and only the sums of each cell are kept (not the rows)."""

    def __init__(self) -> None:
        self.groups: dict[tuple[str, str, str], _Cell] = {}

    def add(self, row: Mapping[str, Any]) -> None:
        key = (row["planner_label"], row["object"], row["task"])
        cell = self.groups.get(key)
        if cell is None:
            cell = self.groups[key] = _Cell()
        cell.add(row)

    def summaries(self) -> list[CellSummary]:
        out = []
        for (planner, obj, task), c in self.groups.items():
            reward, clipped = c.clipped()
            n = c.reward.n
            out.append(CellSummary(planner=planner, object=obj, task=task, reward=reward, basu_reward_pct=c.basu / n,
                                   success=c.solved / n, steps=c.steps / n, tokens=c.tokens / n, lowest=c.lowest,
                                   ci_clipped=clipped))
        return out


def summarize(episodes: Iterable[Mapping[str, Any]]) -> list[CellSummary]:
    """Mean reward % (95 % t interval, cut to the possible range), Basu reward %, share solved, steps and LLM tokens
    per planner label × object × task, in the order the cells first appear."""
    return fed(Cells(), episodes).summaries()


@functools.lru_cache(maxsize=4096)
def _lowest_of(task: str, max_reward: float, basu_max_reward: float) -> float:
    return lowest_reward_pct(task, max_reward, basu_max_reward)


def _lowest(row: Mapping[str, Any]) -> float:
    """The lowest reward % the episode could have scored (-inf for a row without its maxima)."""
    if row.get("max_reward") is None or row.get("basu_max_reward") is None:
        return -math.inf
    return _lowest_of(str(row["task"]), float(row["max_reward"]), float(row["basu_max_reward"]))


def averages(cells: Sequence[CellSummary]) -> list[AverageSummary]:
    """Mean over objects of the per-object means, per planner and task."""
    groups: dict[tuple[str, str], list[CellSummary]] = defaultdict(list)
    for c in cells:
        groups[(c.planner, c.task)].append(c)
    out = []
    for (planner, task), cs in groups.items():
        lowest = float(np.mean([c.lowest for c in cs]))
        ci, clipped = clip_ci(mean_of_means_ci([c.reward for c in cs]), lowest, 100.0)
        out.append(AverageSummary(planner, task, ci.mean, ci.low, ci.high, len(cs), ci.n, clipped, ci.missing))
    return out


def default_comparisons(planners: Sequence[dict[str, Any]]) -> list[tuple[str, str]]:
    """Pair each planner that declares a ``baseline`` (``llm+hcm`` → ``llm``, ``pomcp+hcm`` → ``pomcp``;
    :class:`~causalplan.planners.registry.PlannerInfo`) with it (same other options when ambiguous)."""
    from causalplan.planners.registry import baseline_of

    ignore = {"alpha", "beta", "prior", "name"}
    pairs = []
    for p in planners:
        baseline = baseline_of(p["name"])
        if baseline is None:
            continue
        base = [q for q in planners if q["name"] == baseline]
        if len(base) > 1:
            same = {k: v for k, v in p["options"].items() if k not in ignore}
            base = [q for q in base if {k: v for k, v in q["options"].items() if k not in ignore} == same]
        if len(base) == 1:
            pairs.append((p["label"], base[0]["label"]))
    return pairs


def is_llm_row(row: Mapping[str, Any], known: Mapping[str, Any] | None = None) -> bool:
    """Whether an episode row is of an LLM planner, as its planner declares (``PlannerInfo.llm``); for a
    planner no longer registered (a store written with a plugin planner), whether its stored settings name an LLM.
    ``known``: the planner registry (:func:`~causalplan.planners.registry.planners`), looked up once by a caller
    that tests many rows."""
    info = _declared(row, known)
    if info is None:
        settings = row.get("planner_settings")
        return isinstance(settings, dict) and "llm" in settings
    return bool(info.llm)


def is_llm_hcm_row(row: Mapping[str, Any], known: Mapping[str, Any] | None = None) -> bool:
    """Whether an episode row is of an LLM planner with a declared baseline (``llm+hcm`` → ``llm``: the one
    with an HCM and β); for a planner no longer registered, an LLM row with a swept β."""
    info = _declared(row, known)
    if info is None:
        return is_llm_row(row, known) and (row.get("axes") or {}).get("beta") is not None
    return bool(info.llm and info.baseline is not None)


def _declared(row: Mapping[str, Any], known: Mapping[str, Any] | None) -> Any:
    """The row's planner's declaration (``PlannerInfo``), None for a planner no longer registered."""
    from causalplan.planners.registry import planners

    return (known if known is not None else planners()).get(str(row.get("planner")))


class Pairs:
    """The reward % of the episodes of some planner labels (those of the comparisons), added one row at a time, by
    (object, task, fault, run) and causal model: what :meth:`compare` pairs. Only those labels' rewards are kept,
    compactly (a cell's key once, its names shared; per label and cell the (model, reward) of its one model, a
    mapping when it has several): a million compared episodes (500,000 cells) take ~300 MB, not the rows' 3 GB."""

    def __init__(self, labels: Iterable[str]) -> None:
        self.labels = set(labels)
        self._ids: dict[tuple[Any, ...], int] = {}  # (object, task, fault, run) -> its index in _keys
        self._keys: list[tuple[Any, ...]] = []
        self._names: dict[Any, Any] = {}  # one copy of each object, task, fault and model name
        #: label -> cell index -> (model, reward) of the cell's one model, or {model: reward} in the order first seen
        self._rewards: dict[str, dict[int, tuple[str, float] | dict[str, float]]] = {label: {} for label in self.labels}

    def add(self, e: Mapping[str, Any]) -> None:
        rewards = self._rewards.get(e["planner_label"])
        if rewards is None:
            return
        names = self._names
        key = (names.setdefault(e["object"], e["object"]), names.setdefault(e["task"], e["task"]),
               names.setdefault(e["fault"], e["fault"]), e["run_index"])
        cell = self._ids.get(key)
        if cell is None:
            cell = self._ids[key] = len(self._keys)
            self._keys.append(key)
        model = str((e.get("axes") or {}).get("causal_model") or (e.get("causal_model") or {}).get("name", ""))
        model = names.setdefault(model, model)
        reward = float(e["reward_pct"])
        seen = rewards.get(cell)
        if seen is None:
            rewards[cell] = (model, reward)
        elif isinstance(seen, tuple):  # a second episode of the cell: the same model (the last one counts) or another
            rewards[cell] = (model, reward) if seen[0] == model else {seen[0]: seen[1], model: reward}
        else:
            seen[model] = reward

    def compare(self, treatment: str, baseline: str, seed: int = 0) -> list[Comparison]:
        """:func:`compare` of the rows added (``treatment`` and ``baseline`` among the labels)."""
        return _compare(self._pairs(treatment, baseline), treatment, baseline, seed)

    def _pairs(self, treatment: str, baseline: str) -> _Paired:
        """The pairs, cell by cell (in the order of the cells' keys as text): with a causal-model axis a cell holds
        one episode per model: pair equal models, or every model of one side with the other side's single episode
        (a planner without the HCM plays once per cell)."""
        t_rewards, b_rewards = self._rewards.get(treatment, {}), self._rewards.get(baseline, {})
        cells = sorted(set(t_rewards) | set(b_rewards), key=lambda c: str(self._keys[c]))
        groups: dict[tuple[str, str], int] = {}  # (object, task) -> index, in the order first paired
        group, t_values, b_values = array("l"), array("d"), array("d")
        for cell in cells:
            t, b = _by_model(t_rewards.get(cell)), _by_model(b_rewards.get(cell))
            if len(t) == 1 or len(b) == 1:
                pairs = [(x, y) for x in t.values() for y in b.values()] if min(len(t), len(b)) == 1 else []
            else:
                pairs = [(t[m], b[m]) for m in sorted(set(t) & set(b))]
            if pairs:
                obj, task = self._keys[cell][:2]
                g = groups.setdefault((obj, task), len(groups))
                for x, y in pairs:
                    group.append(g)
                    t_values.append(x)
                    b_values.append(y)
        return _Paired(list(groups), np.asarray(group, dtype=int), np.asarray(t_values), np.asarray(b_values))


def _by_model(rewards: tuple[str, float] | dict[str, float] | None) -> dict[str, float]:
    if rewards is None:
        return {}
    return {rewards[0]: rewards[1]} if isinstance(rewards, tuple) else rewards


@dataclass(frozen=True)
class _Paired:
    """Paired rewards: pair i is of group ``groups[group[i]]`` (object, task), treatment ``t[i]``, baseline ``b[i]``."""

    groups: list[tuple[str, str]]
    group: np.ndarray
    t: np.ndarray
    b: np.ndarray


def compare(
    episodes: Iterable[Mapping[str, Any]], treatment: str, baseline: str, seed: int = 0
) -> list[Comparison]:
    """Paired comparison over matching episodes (same object, task, fault and run)."""
    return fed(Pairs((treatment, baseline)), episodes).compare(treatment, baseline, seed)


def _compare(paired: _Paired, treatment: str, baseline: str, seed: int) -> list[Comparison]:
    group_task = np.asarray([task for _, task in paired.groups], dtype=object)
    pair_task = group_task[paired.group] if paired.group.size else np.asarray([], dtype=object)
    tasks = [t for t in TASK_ORDER if bool((pair_task == t).any())]
    out = []
    for task in [*tasks, "all"] if len(tasks) > 1 else tasks:
        chosen = np.ones(paired.group.size, dtype=bool) if task == "all" else pair_task == task
        if not chosen.any():
            continue
        t_values, b_values, group = paired.t[chosen], paired.b[chosen], paired.group[chosen]
        diffs = t_values - b_values
        n = int(diffs.size)
        low, high = paired_bootstrap_ci(diffs, seed=seed, min_pairs=MIN_PAIRS)
        test = wilcoxon_signed_rank(diffs)
        # the paper's "improvement over the baseline": of the means over objects
        present = [g for g in range(len(paired.groups)) if bool((group == g).any())]
        t_mean = float(np.mean([np.mean(t_values[group == g]) for g in present]))
        b_mean = float(np.mean([np.mean(b_values[group == g]) for g in present]))
        rel = 100.0 * (t_mean - b_mean) / b_mean if b_mean > 1e-12 else math.nan
        notes = []
        if n < MIN_PAIRS:
            notes.append(f"too few pairs ({n} < {MIN_PAIRS}): no interval")
        if 0 < test.n < MIN_PAIRS:
            notes.append(f"too few non-zero differences ({test.n} < {MIN_PAIRS}): p cannot be below 0.05")
        if not b_mean > 1e-12:
            notes.append(f"baseline {b_mean:.1f} % ≤ 0: no relative change (see Δ in pp)")
        out.append(
            Comparison(
                treatment, baseline, task, n, t_mean, b_mean, float(np.mean(diffs)), low, high, rel,
                int((diffs > 1e-12).sum()), int((np.abs(diffs) <= 1e-12).sum()), int((diffs < -1e-12).sum()),
                test.p_value, f"Wilcoxon signed-rank ({test.method})", "; ".join(notes),
            )
        )
    return out


# ----- writing ----------------------------------------------------------------------------
def _fmt(x: float, digits: int = 1) -> str:
    return "–" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.{digits}f}"


def cell_rows(cells: Sequence[CellSummary], planners: Sequence[str]) -> list[dict[str, Any]]:
    order = {p: i for i, p in enumerate(planners)}
    objs = {o: i for i, o in enumerate(object_order([c.object for c in cells]))}
    ordered = sorted(cells, key=lambda c: (TASK_ORDER.index(c.task) if c.task in TASK_ORDER else 9,
                                           objs[c.object], order.get(c.planner, 99), c.planner))
    return [
        {
            "task": c.task,
            "object": c.object,
            "planner": c.planner,
            "episodes": c.reward.n,
            "reward_pct": round(c.reward.mean, 3),
            "ci_low": None if math.isnan(c.reward.low) else round(c.reward.low, 3),
            "ci_high": None if math.isnan(c.reward.high) else round(c.reward.high, 3),
            "ci_clipped": c.ci_clipped,
            "ci_missing": c.reward.missing,
            "basu_reward_pct": round(c.basu_reward_pct, 3),
            "success_rate": round(c.success, 4),
            "mean_steps": round(c.steps, 3),
            "llm_tokens_per_episode": round(c.tokens, 1),
        }
        for c in ordered
    ]


#: First characters that make a spreadsheet read a cell as a formula (CSV injection).
FORMULA_STARTS = ("=", "+", "-", "@", "\t", "\r")


def csv_cell(value: Any) -> Any:
    """A CSV cell: a text that a spreadsheet would run as a formula gets a leading ``'``.

    Only texts are changed; numbers (negative ones too) stay numbers. Leading whitespace is looked
    past (a spreadsheet trims it: `` =HYPERLINK(…)`` is a formula too).
    """
    if isinstance(value, str) and (value.startswith(FORMULA_STARTS) or value.lstrip().startswith(FORMULA_STARTS)):
        return "'" + value
    return value


def write_csv(path: Path, rows: Sequence[dict[str, Any]]) -> None:
    with path.open("w", newline="", encoding="utf-8") as f:
        if not rows:
            return
        w = csv.DictWriter(f, fieldnames=[csv_cell(k) for k in rows[0]])
        w.writeheader()
        w.writerows({csv_cell(k): csv_cell(v) for k, v in r.items()} for r in rows)


def md_cell(value: Any) -> str:
    """A Markdown table cell: HTML escaped (no raw tags from labels), ``|`` escaped, on one line."""
    text = html.escape(str(value), quote=False).replace("|", "\\|")
    return " ".join(text.splitlines()) if "\n" in text or "\r" in text else text


def markdown_table(header: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    lines = ["| " + " | ".join(md_cell(h) for h in header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(md_cell(x) for x in r) + " |" for r in rows]
    return "\n".join(lines) + "\n"


#: The mark of an interval cut to the possible range, and the note that explains it.
CLIPPED_MARK = "†"
CLIPPED_NOTE = "† the 95 % interval ran outside the possible range of reward % and is cut to it."


def ci_text(row: Mapping[str, Any], low: str = "ci_low", high: str = "ci_high") -> str:
    """``[low, high]`` of a table row, marked † when it was cut to the possible range; without one, why
    (``– (n too small)``, ``– (no spread)``)."""
    if row.get(low) is None or row.get(high) is None:
        return f"– ({row['ci_missing']})" if row.get("ci_missing") else "–"
    cut = str(row.get("ci_clipped") or "")
    lo, hi = (CLIPPED_MARK if "low" in cut else ""), (CLIPPED_MARK if "high" in cut else "")
    a, b = (f"{row[k]:.1f}" if _number(row[k]) else str(row[k]) for k in (low, high))  # a crafted store's text as is
    return f"[{a}{lo}, {b}{hi}]"


def cells_markdown(rows: Sequence[dict[str, Any]]) -> str:
    body = [
        [r["task"], r["object"], r["planner"], r["episodes"], _fmt(r["reward_pct"]), ci_text(r),
         _fmt(r["basu_reward_pct"]), _fmt(100 * r["success_rate"], 0), _fmt(r["mean_steps"])]
        for r in rows
    ]
    table = markdown_table(
        ["task", "object", "planner", "episodes", "reward %", "95 % CI", "Basu reward %", "solved %", "steps"], body
    )
    return table + (f"\n{CLIPPED_NOTE}\n" if any(r.get("ci_clipped") for r in rows) else "")


def average_rows(avgs: Sequence[AverageSummary], planners: Sequence[str]) -> list[dict[str, Any]]:
    order = {p: i for i, p in enumerate(planners)}
    ordered = sorted(avgs, key=lambda a: (TASK_ORDER.index(a.task) if a.task in TASK_ORDER else 9,
                                          order.get(a.planner, 99)))
    return [
        {"task": a.task, "planner": a.planner, "objects": a.objects, "episodes": a.episodes,
         "reward_pct": round(a.mean, 3),
         "ci_low": None if math.isnan(a.low) else round(a.low, 3),
         "ci_high": None if math.isnan(a.high) else round(a.high, 3), "ci_clipped": a.ci_clipped,
         "ci_missing": a.missing}
        for a in ordered
    ]


def comparison_rows(comps: Sequence[Comparison]) -> list[dict[str, Any]]:
    return [
        {"treatment": c.treatment, "baseline": c.baseline, "task": c.task, "pairs": c.pairs,
         "treatment_pct": round(c.treatment_mean, 3), "baseline_pct": round(c.baseline_mean, 3),
         "mean_diff_pp": round(c.diff_mean, 3),
         "diff_ci_low": None if math.isnan(c.diff_low) else round(c.diff_low, 3),
         "diff_ci_high": None if math.isnan(c.diff_high) else round(c.diff_high, 3),
         "relative_improvement_pct": None if math.isnan(c.relative_pct) else round(c.relative_pct, 2),
         "wins": c.wins, "ties": c.ties, "losses": c.losses, "p_value": c.p_value, "test": c.test, "notes": c.notes}
        for c in comps
    ]


#: The mark of a p value from too few pairs (:data:`~causalplan.report.stats.MIN_PAIRS`), and its note.
FEW_MARK = "‡"
FEW_NOTE = (f"‡ fewer than {MIN_PAIRS} pairs (non-zero differences): the signed-rank test cannot give p < 0.05, "
            "and no bootstrap interval is given.")


def p_text(row: Mapping[str, Any]) -> str:
    """A comparison's p value, marked ‡ when it comes from too few pairs (a value that is no number, as stored)."""
    few = "non-zero differences" in str(row.get("notes") or "")
    p = row.get("p_value")
    return f"{p:.3g}{FEW_MARK if few else ''}" if _number(p) else str(p)


def relative_text(row: Mapping[str, Any]) -> str:
    """``+38.7 %``, or why there is none (a baseline ≤ 0)."""
    value = row.get("relative_improvement_pct")
    if value is None:
        return "– (baseline ≤ 0)"
    return f"{value:+.1f} %" if _number(value) else str(value)


def _number(x: Any) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool)


def comparisons_markdown(rows: Sequence[dict[str, Any]]) -> str:
    body = [
        [f"{r['treatment']} vs {r['baseline']}", r["task"], r["pairs"], _fmt(r["treatment_pct"]),
         _fmt(r["baseline_pct"]), _fmt(r["mean_diff_pp"]),
         ("– (too few pairs)" if r["pairs"] < MIN_PAIRS else "–") if r["diff_ci_low"] is None
         else f"[{r['diff_ci_low']:.1f}, {r['diff_ci_high']:.1f}]",
         relative_text(r), f"{r['wins']}/{r['ties']}/{r['losses']}", p_text(r)]
        for r in rows
    ]
    table = markdown_table(
        ["comparison", "task", "pairs", "treatment %", "baseline %", "Δ (pp)", "95 % CI of Δ (bootstrap)",
         "relative change (positive baseline only)", "wins/ties/losses", "p (Wilcoxon)"], body
    )
    return table + (f"\n{FEW_NOTE}\n" if any(FEW_MARK in p_text(r) for r in rows) else "")


# ----- grid axes: causal models, α × β, evolving models ----------------------------
#: Causal-model kinds as the report's tables name them, in column order.
MODEL_KINDS = ("expert", "crowd", "aggregate", "ensemble", "chatgpt", "llm", "none", "file", "other")


def model_kind(name: str | None) -> str:
    """``crowd#37`` → crowd, ``llm:smollm2`` → llm, ``file:x.txt:3`` → file, ``expert`` → expert…"""
    text = str(name or "")
    for kind in ("crowd", "aggregate", "ensemble", "chatgpt"):
        if text == kind or text.startswith(f"{kind}#"):
            return kind
    if text.startswith("llm:"):
        return "llm"
    if text.startswith("file:"):
        return "file"
    return text if text in ("expert", "none") else "other"


def _axes(e: Mapping[str, Any]) -> dict[str, Any]:
    from causalplan.experiments.axes import axes_of

    return axes_of(e)


#: The grid axes the report draws when the episodes have them (:func:`has_axis`).
AXES = ("causal_model", "alpha", "beta", "evolve")


class AxesSeen:
    """Which of :data:`AXES` episode rows added one at a time take more than one value of for some planner, object
    and task (``evolve``: any evolving episode); keeps the distinct values only."""

    def __init__(self) -> None:
        self.values: dict[tuple[Any, ...], tuple[set[str], ...]] = {}
        self.evolve = False

    def add(self, e: Mapping[str, Any]) -> None:
        a = _axes(e)
        key = (a.get("planner"), e["object"], e["task"])
        seen = self.values.get(key)
        if seen is None:
            seen = self.values[key] = (set(), set(), set())
        for values, axis in zip(seen, AXES, strict=False):
            values.add(str(a.get(axis)))
        self.evolve = self.evolve or bool(a.get("evolve"))

    def has(self, axis: str) -> bool:
        if axis == "evolve":
            return self.evolve
        i = AXES.index(axis)
        return any(len(v[i]) > 1 for v in self.values.values())


def has_axis(episodes: Iterable[Mapping[str, Any]], axis: str) -> bool:
    """Whether the episodes take more than one value of ``axis`` for some planner (``evolve``: any evolving one)."""
    return fed(AxesSeen(), episodes).has(axis)


@dataclass(frozen=True)
class ModelSummary:
    """One planner's reward on one object and task, per causal model: the crowd's participants and the others."""

    task: str
    object: str
    planner: str
    participants: dict[str, float]  # crowd#K -> the participant's mean reward %
    others: dict[str, MeanCI]  # expert, aggregate, ... -> mean reward %

    @property
    def crowd(self) -> MeanCI:
        return mean_ci(list(self.participants.values()))


class ModelGroups:
    """:func:`model_summaries` of episode rows added one at a time (the sums per group, not the rows)."""

    def __init__(self) -> None:
        self.groups: dict[tuple[str, str, str], dict[str, Moments]] = defaultdict(lambda: defaultdict(Moments))

    def add(self, e: Mapping[str, Any]) -> None:
        self.groups[(e["task"], e["object"], e["planner_label"])][str(_axes(e).get("causal_model"))].add(
            float(e["reward_pct"]))

    def summaries(self) -> list[ModelSummary]:
        return _model_summaries(self.groups)


def model_summaries(episodes: Iterable[Mapping[str, Any]]) -> list[ModelSummary]:
    """Per task, object and planner label with several causal models: each model's mean reward %."""
    return fed(ModelGroups(), episodes).summaries()


def _model_summaries(groups: Mapping[tuple[str, str, str], Mapping[str, Moments]]) -> list[ModelSummary]:
    out = []
    for (task, obj, planner), by_model in groups.items():
        if len(by_model) < 2:
            continue
        participants = {m: v.mean for m, v in by_model.items() if model_kind(m) == "crowd"}
        others = {m: v.ci() for m, v in by_model.items() if model_kind(m) != "crowd"}
        out.append(ModelSummary(task, obj, planner, participants, others))
    objs = {o: i for i, o in enumerate(object_order([s.object for s in out]))}
    return sorted(out, key=lambda s: (TASK_ORDER.index(s.task) if s.task in TASK_ORDER else 9, objs[s.object], s.planner))


def model_table_rows(
    summaries: Sequence[ModelSummary], llm_f1: dict[tuple[str, str], float] | None = None
) -> list[dict[str, Any]]:
    """Expert vs crowd mean ± SE vs aggregate vs ensemble vs ChatGPT vs LLM-made (and none), per planner, object and task;
    with ``llm_f1`` ((task, object) -> the LLM-made models' mean edge F1 vs the expert's) also column ``llm_f1``."""
    rows = []
    for s in summaries:
        crowd = s.crowd
        row: dict[str, Any] = {"task": s.task, "object": s.object, "planner": s.planner}
        row["expert"] = round(s.others["expert"].mean, 3) if "expert" in s.others else None
        row["crowd_participants"] = crowd.n
        row["crowd_mean"] = None if crowd.n == 0 else round(crowd.mean, 3)
        row["crowd_se"] = None if crowd.n < 2 else round(crowd.se, 3)
        for kind in ("aggregate", "ensemble", "chatgpt", "llm", "none"):
            values = [ci.mean for m, ci in s.others.items() if model_kind(m) == kind]
            row[kind] = round(float(np.mean(values)), 3) if values else None
        if llm_f1:
            row["llm_f1"] = llm_f1.get((s.task, s.object)) if row["llm"] is not None else None
        rows.append(row)
    return rows


@dataclass(frozen=True)
class AxisPoint:
    task: str
    planner: str  # the config's label (without the swept values)
    alpha: Any
    beta: Any
    reward: MeanCI


def reward_ci(rows: Iterable[Mapping[str, Any]]) -> MeanCI:
    """Mean reward % of episode rows with its 95 % t interval, cut to the rows' possible range."""
    return fed(RewardGroup(), rows).ci()


class AxisGroups:
    """:func:`axis_points` of episode rows added one at a time (the sums per point, not the rows)."""

    def __init__(self, axis: str) -> None:
        self.axis = axis
        self.groups: dict[tuple[Any, ...], RewardGroup] = defaultdict(RewardGroup)

    def add(self, e: Mapping[str, Any]) -> None:
        a = _axes(e)
        if a.get("alpha") is None:
            return
        beta = a.get("beta") if self.axis == "alpha_beta" else None
        self.groups[(e["task"], a.get("planner"), a.get("alpha"), beta)].add(e)

    def points(self) -> list[AxisPoint]:
        return [AxisPoint(t, p, al, b, v.ci()) for (t, p, al, b), v in self.groups.items()]


def axis_points(episodes: Iterable[Mapping[str, Any]], axis: str) -> list[AxisPoint]:
    """Mean reward % per task, planner and value of ``axis`` (alpha, or alpha × beta), pooled over the rest."""
    return fed(AxisGroups(axis), episodes).points()


def best_cell(points: Sequence[AxisPoint]) -> AxisPoint | None:
    return max(points, key=lambda p: p.reward.mean, default=None)


@dataclass(frozen=True)
class ChainPoint:
    task: str
    line: str  # planner label · starting model kind
    evolve: bool
    index: int
    reward: MeanCI


class ChainGroups:
    """:func:`chain_points` of episode rows added one at a time (the sums per point, not the rows)."""

    def __init__(self) -> None:
        self.groups: dict[tuple[Any, ...], RewardGroup] = defaultdict(RewardGroup)

    def add(self, e: Mapping[str, Any]) -> None:
        a = _axes(e)
        index = a.get("episode_index")
        if index is None:
            return
        line = f"{e['planner_label']} · {model_kind(a.get('causal_model'))}"
        self.groups[(e["task"], line, bool(a.get("evolve")), int(index))].add(e)

    def points(self) -> list[ChainPoint]:
        return [ChainPoint(t, line, ev, i, v.ci())
                for (t, line, ev, i), v in sorted(self.groups.items(), key=lambda kv: str(kv[0]))]


def chain_points(episodes: Iterable[Mapping[str, Any]]) -> list[ChainPoint]:
    """Mean reward % at each episode index, per task, planner label and starting model kind (evolving and fixed)."""
    return fed(ChainGroups(), episodes).points()


class Adds(Protocol):
    """An accumulator of episode rows (:class:`Cells`, :class:`Pairs`, :class:`AxisGroups`…)."""

    def add(self, e: Mapping[str, Any]) -> None: ...


A = TypeVar("A", bound=Adds)


def fed(acc: A, episodes: Iterable[Mapping[str, Any]]) -> A:
    """``acc`` with every one of ``episodes`` added."""
    for e in episodes:
        acc.add(e)
    return acc
