"""What the LLM got wrong, counted: failure-class rates and per-episode measures.

Each step of an LLM planner (``llm``, ``llm+hcm``) acted on one answer, whose class
(:class:`~causalplan.llm.parsing.FailureClass`) was fixed when it was parsed and is stored with
the step (``LLMCall.failure``). A step that drew several answers (``samples: k``) counts the
answer it selected; the others are kept in the step's log. Per group of answers:

- the share of each class with its Wilson 95 % interval (:func:`~causalplan.report.stats.wilson_ci`);
- per episode (averaged over the group's episodes): the steps to the first valid new answer
  (``ok-new`` or ``ok-but-overridden``; episodes that never give one count as their length + 1,
  the step they would have needed at least), the longest run of consecutive ``repeat`` answers;
- tokens per useful step: all LLM tokens of the group (prompt + completion, every sample) over
  its number of valid new answers (None when there is none).

Groups (``--by``): planner × LLM × object × task (default), or planner × LLM (``model``),
planner × object (``object``), planner × task (``task``). ``causalplan failures STORE`` prints
:func:`failures_text`; the report writes ``failures.csv``, a table and ``fig_failures``.
"""

from __future__ import annotations

import math
from collections import defaultdict
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any, Literal

from causalplan.errors import ConfigError
from causalplan.llm.parsing import VALID_NEW_CLASSES, FailureClass
from causalplan.planners.record import EpisodeRecord, llm_calls, step_failure
from causalplan.planners.registry import planners
from causalplan.report.source import damaged_rows, open_store, pick_experiment, readable
from causalplan.report.stats import wilson_ci
from causalplan.report.tables import is_llm_row

FAILURE_CLASSES: tuple[FailureClass, ...] = tuple(FailureClass)
GroupBy = Literal["cell", "model", "object", "task"]
GROUP_BY: tuple[str, ...] = ("cell", "model", "object", "task")
_GROUP_FIELDS: dict[str, tuple[str, ...]] = {
    "cell": ("planner", "llm", "object", "task"),
    "model": ("planner", "llm"),
    "object": ("planner", "object"),
    "task": ("planner", "task"),
}


#: One colour per class: the stacked-bar figure and the HTML decision log (greens usable, reds wasted).
FAILURE_COLOURS: dict[FailureClass, str] = {
    FailureClass.OK_NEW: "#2e9e4f",
    FailureClass.OK_BUT_OVERRIDDEN: "#9fd69b",
    FailureClass.REPEAT: "#f2a93b",
    FailureClass.HALLUCINATED_PART: "#d9412b",
    FailureClass.WRONG_ARITY: "#a83262",
    FailureClass.WRONG_VERB: "#7a3fa0",
    FailureClass.UNPARSEABLE: "#6b6b6b",
    FailureClass.EMPTY: "#b5b5b5",
    FailureClass.TRUNCATED: "#3b6fb6",
}


@dataclass(frozen=True)
class EpisodeFailures:
    """The failure measures of one episode."""

    classes: tuple[FailureClass, ...]  # the class of the answer each step acted on
    first_valid_step: int | None  # 1-based step of the first valid new answer (None: never)
    longest_repeat_run: int
    tokens: int  # LLM tokens, every sample
    useful_steps: int  # steps whose answer was valid and new
    beta_fallbacks: int = 0  # steps whose β fell back to 0.7 (beta logprobs, logprobs_fallback, no logprobs)

    @property
    def tokens_per_useful_step(self) -> float | None:
        return self.tokens / self.useful_steps if self.useful_steps else None


def episode_failures(record: EpisodeRecord) -> EpisodeFailures | None:
    """The measures of an episode with a trajectory, or None if no step carries an LLM answer."""
    classes = [c for c in (step_failure(s) for s in record.steps) if c is not None]
    if not classes:
        return None
    first = next((i + 1 for i, c in enumerate(classes) if c in VALID_NEW_CLASSES), None)
    longest = run = 0
    for c in classes:
        run = run + 1 if c is FailureClass.REPEAT else 0
        longest = max(longest, run)
    tokens = sum(c.prompt_tokens + c.completion_tokens for s in record.steps for c in llm_calls(s.info))
    useful = sum(c in VALID_NEW_CLASSES for c in classes)
    fallbacks = sum(getattr(getattr(s.info, "llm", None), "beta_source", None) == "fallback" for s in record.steps)
    return EpisodeFailures(tuple(classes), first, longest, tokens, useful, fallbacks)


def llm_label(record: EpisodeRecord) -> str:
    """The LLM of an episode, as its planner settings name it (model id, else the spec)."""
    s = record.planner_settings
    return str(s.get("model") or s.get("llm") or "")


@dataclass(frozen=True)
class FailureRow:
    """One group's counts, rates with Wilson intervals, and episode means."""

    group: dict[str, str]
    episodes: int
    answers: int
    counts: dict[FailureClass, int]
    steps_to_first_valid: float
    longest_repeat_run: float
    tokens_per_useful_step: float | None
    beta_fallbacks: int = 0  # steps whose β was the fallback 0.7, not the answer's logprobs

    def rate(self, cls: FailureClass) -> float:
        return self.counts[cls] / self.answers if self.answers else math.nan

    def ci(self, cls: FailureClass) -> tuple[float, float]:
        return wilson_ci(self.counts[cls], self.answers)


def summarize_failures(records: Iterable[EpisodeRecord], by: str = "cell") -> list[FailureRow]:
    """The rows of the failure table, grouped as ``by`` says (:data:`GROUP_BY`), in first-seen order."""
    if by not in _GROUP_FIELDS:
        raise ValueError(f"by must be one of {', '.join(GROUP_BY)}, got {by!r}")
    fields = _GROUP_FIELDS[by]
    groups: dict[tuple[str, ...], list[EpisodeFailures]] = defaultdict(list)  # not the records: they may be many
    for r in records:
        f = episode_failures(r)
        if f is None:
            continue
        values = {"planner": r.planner_label or r.planner, "llm": llm_label(r), "object": r.object, "task": r.task}
        groups[tuple(values[k] for k in fields)].append(f)
    rows = []
    for key, members in groups.items():
        counts = {c: 0 for c in FAILURE_CLASSES}
        for f in members:
            for c in f.classes:
                counts[c] += 1
        useful = sum(f.useful_steps for f in members)
        tokens = sum(f.tokens for f in members)
        firsts = [f.first_valid_step if f.first_valid_step is not None else len(f.classes) + 1 for f in members]
        rows.append(
            FailureRow(
                group=dict(zip(fields, key, strict=True)),
                episodes=len(members),
                answers=sum(len(f.classes) for f in members),
                counts=counts,
                steps_to_first_valid=sum(firsts) / len(firsts),
                longest_repeat_run=sum(f.longest_repeat_run for f in members) / len(members),
                tokens_per_useful_step=tokens / useful if useful else None,
                beta_fallbacks=sum(f.beta_fallbacks for f in members),
            )
        )
    return rows


def _r(x: float | None, digits: int = 4) -> float | None:
    return None if x is None or math.isnan(x) else round(x, digits)


def failure_rows(rows: Sequence[FailureRow]) -> list[dict[str, Any]]:
    """Flat dicts (CSV / HTML): the group, counts, and per class ``CLASS`` (rate), ``CLASS_low``, ``CLASS_high``."""
    out = []
    for row in rows:
        d: dict[str, Any] = {**row.group, "episodes": row.episodes, "answers": row.answers}
        for c in FAILURE_CLASSES:
            lo, hi = row.ci(c)
            d[f"{c}"] = _r(row.rate(c))
            d[f"{c}_low"] = _r(lo)
            d[f"{c}_high"] = _r(hi)
        d["steps_to_first_valid"] = _r(row.steps_to_first_valid, 3)
        d["longest_repeat_run"] = _r(row.longest_repeat_run, 3)
        d["tokens_per_useful_step"] = _r(row.tokens_per_useful_step, 1)
        d["beta_fallback_steps"] = row.beta_fallbacks
        out.append(d)
    return out


def _pct(row: FailureRow, c: FailureClass) -> str:
    lo, hi = row.ci(c)
    return f"{100 * row.rate(c):.0f} [{100 * lo:.0f}–{100 * hi:.0f}]"


def failure_table(rows: Sequence[FailureRow]) -> tuple[list[str], list[list[str]]]:
    """Header and text cells: the group, answers, ``rate % [95 % CI]`` per class, the episode measures."""
    fields = list(rows[0].group) if rows else ["planner"]
    header = [*fields, "answers", *[str(c) for c in FAILURE_CLASSES], "1st valid", "max repeats", "tokens/useful"]
    body = []
    for row in rows:
        tpu = row.tokens_per_useful_step
        body.append([*row.group.values(), str(row.answers), *[_pct(row, c) for c in FAILURE_CLASSES],
                     f"{row.steps_to_first_valid:.1f}", f"{row.longest_repeat_run:.1f}", "–" if tpu is None else f"{tpu:,.0f}"])
    return header, body


def failures_text(rows: Sequence[FailureRow]) -> str:
    """The table as aligned plain text (the terminal)."""
    if not rows:
        return "No LLM answers in these episodes.\n"
    header, body = failure_table(rows)
    widths = [max(len(h), *(len(r[i]) for r in body)) for i, h in enumerate(header)]
    lines = ["  ".join(h.ljust(w) for h, w in zip(header, widths, strict=True))]
    lines += ["  ".join(x.ljust(w) for x, w in zip(r, widths, strict=True)) for r in body]
    note = ("rate % [Wilson 95 % CI] of the answer each step acted on; 1st valid: mean steps to the first valid new "
            "answer; max repeats: mean longest run of repeats; tokens/useful: LLM tokens per valid new answer")
    return "\n".join(line.rstrip() for line in lines) + "\n\n" + note + "\n"


def store_failures(store: str, *, experiment: str | None = None, by: str = "cell") -> list[FailureRow]:
    """The failure table of one experiment of a results store (``causalplan failures STORE``)."""
    with damaged_rows(store):
        return _store_failures(store, experiment=experiment, by=by)


def _store_failures(store: str, *, experiment: str | None, by: str) -> list[FailureRow]:
    if by not in _GROUP_FIELDS:
        raise ConfigError(f"--by {by}: must be one of model, object, task")
    st = open_store(store)
    try:
        with readable(store):
            exp = pick_experiment(st, experiment)
            rows = st.episodes(exp["id"], with_trajectory=False)
            known = planners()
            keys = [r["episode_key"] for r in rows if is_llm_row(r, known)]
            records = st.records(exp["id"], keys=keys) if keys else []
    finally:
        st.close()
    return summarize_failures(records, by)
