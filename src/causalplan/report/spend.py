"""What the LLM requests of an experiment cost: per planner × model from the episodes' own calls, and the plan's
estimate (the plan the last run started from, ``llm_plans``) beside what was paid (``llm_spend``).

From the stored episodes (each step's :class:`~causalplan.planners.record.LLMCall`, every sample): requests, those
paid (sent: ``cache_hit`` false) and those the response cache answered, their prompt (and provider-cached prompt),
completion and reasoning tokens, USD (``cost_usd``: None on a call means no price was known, and such calls are
counted as ``unpriced``; a free backend's calls cost nothing, recorded or not), retries (attempts beyond the first) and
HTTP 429s; then USD per episode and per solved episode (one that reached its goal). Episodes only count what they
kept: the requests of episodes that never finished (a budget stop, a kill) are in the store's spend table, which the
plan-vs-spent table reads.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from causalplan.llm.pricing import FREE_BACKENDS
from causalplan.planners.record import EpisodeRecord, llm_calls

#: The columns of ``spend.csv`` and the report's table (key, title).
SPEND_COLUMNS: list[tuple[str, str]] = [
    ("planner", "planner"), ("llm", "LLM"), ("episodes", "episodes"), ("solved", "solved"),
    ("requests", "requests"), ("paid", "paid"), ("cached", "from the cache"),
    ("paid_prompt_tokens", "paid prompt tokens"), ("paid_cached_prompt_tokens", "of them provider-cached"),
    ("paid_completion_tokens", "paid completion tokens"), ("paid_reasoning_tokens", "of them reasoning"),
    ("cached_tokens", "tokens from the cache"), ("retries", "retries"), ("rate_limited", "HTTP 429s"),
    ("cost_usd", "USD"), ("usd_per_episode", "USD / episode"), ("usd_per_solved", "USD / solved episode"),
]
#: The plan-vs-spent table (key, title).
PLAN_COLUMNS: list[tuple[str, str]] = [
    ("llm", "LLM"), ("planned_calls", "calls planned (at most)"), ("paid_calls", "calls paid"),
    ("planned_tokens", "tokens planned"), ("paid_tokens", "tokens paid"),
    ("planned_usd", "USD planned (at most)"), ("paid_usd", "USD paid"),
]


@dataclass
class SpendRow:
    planner: str
    llm: str
    episodes: int = 0
    solved: int = 0
    requests: int = 0
    paid: int = 0
    cached: int = 0
    paid_prompt_tokens: int = 0
    paid_cached_prompt_tokens: int = 0
    paid_completion_tokens: int = 0
    paid_reasoning_tokens: int = 0
    cached_tokens: int = 0
    retries: int = 0
    rate_limited: int = 0
    cost_usd: float = 0.0
    unpriced: int = 0  # paid calls whose cost is not known (no price)

    def as_dict(self) -> dict[str, Any]:
        priced = self.unpriced == 0
        return {
            "planner": self.planner, "llm": self.llm, "episodes": self.episodes, "solved": self.solved,
            "requests": self.requests, "paid": self.paid, "cached": self.cached,
            "paid_prompt_tokens": self.paid_prompt_tokens, "paid_cached_prompt_tokens": self.paid_cached_prompt_tokens,
            "paid_completion_tokens": self.paid_completion_tokens, "paid_reasoning_tokens": self.paid_reasoning_tokens,
            "cached_tokens": self.cached_tokens, "retries": self.retries, "rate_limited": self.rate_limited,
            "cost_usd": round(self.cost_usd, 6) if priced else None, "unpriced_calls": self.unpriced,
            "usd_per_episode": round(self.cost_usd / self.episodes, 6) if priced and self.episodes else None,
            "usd_per_solved": round(self.cost_usd / self.solved, 6) if priced and self.solved else None,
        }


def llm_name(record: EpisodeRecord) -> str:
    """``backend:model`` of an LLM episode, from its stored settings."""
    s = record.planner_settings
    return f"{s.get('backend', '?')}:{s.get('model', '?')}"


def spend_rows(records: Iterable[EpisodeRecord]) -> list[SpendRow]:
    """One row per planner (label) × LLM, in the order first seen (see the module docstring)."""
    rows: dict[tuple[str, str], SpendRow] = {}
    for rec in records:
        label = rec.planner_label or rec.planner
        key = (label, llm_name(rec))
        row = rows.setdefault(key, SpendRow(*key))
        free = rec.planner_settings.get("backend") in FREE_BACKENDS  # costs nothing, recorded or not
        row.episodes += 1
        row.solved += int(rec.terminal)
        for step in rec.steps:
            for call in llm_calls(step.info):
                row.requests += 1
                row.retries += max(call.attempts - 1, 0)
                row.rate_limited += call.rate_limited
                if call.cache_hit:
                    row.cached += 1
                    row.cached_tokens += call.prompt_tokens + call.completion_tokens
                    continue
                row.paid += 1
                row.paid_prompt_tokens += call.prompt_tokens
                row.paid_cached_prompt_tokens += int(call.cached_prompt_tokens or 0)
                row.paid_completion_tokens += call.completion_tokens
                row.paid_reasoning_tokens += int(call.reasoning_tokens or 0)
                if call.cost_usd is None and not free:
                    row.unpriced += 1
                else:
                    row.cost_usd += call.cost_usd or 0.0
    return list(rows.values())


def plan_rows(plan: Mapping[str, Any] | None, spent: Mapping[tuple[str, str], Any]) -> list[dict[str, Any]]:
    """The plan's estimate per model (what was paid before it plus what it expected to pay; the worst case in
    brackets) beside what the store's spend table holds for the model (``spent``: :meth:`Store.spend_by_model`)."""
    out: list[dict[str, Any]] = []
    planned = {(str(m["backend"]), str(m["model"])): m for m in (plan or {}).get("models", [])}
    for key in list(planned) + [k for k in spent if k not in planned]:
        m, s = planned.get(key), spent.get(key)
        row: dict[str, Any] = {"llm": f"{key[0]}:{key[1]}"}
        if m is not None:
            row["planned_calls"] = f"{m['calls_paid_expected']:,} ({m['calls_paid_worst']:,})"
            row["planned_tokens"] = f"{m['prompt_tokens_paid_expected'] + m['completion_tokens_paid_expected']:,}"
            expected, worst = m.get("cost_usd_expected"), m.get("cost_usd_worst")
            row["planned_usd"] = "no price" if expected is None else f"{_usd(expected)} ({_usd(worst)})"
        if s is not None:
            row["paid_calls"] = s.calls
            row["paid_tokens"] = s.tokens
            row["paid_usd"] = _usd(s.cost_usd) + (f" + {s.unpriced:,} unpriced" if s.unpriced else "")
        out.append(row)
    return out


def _usd(x: float | None) -> str:
    return "–" if x is None else f"${x:,.4f}" if x < 1 else f"${x:,.2f}"


def plan_note(plan: Mapping[str, Any] | None) -> str:
    """One line on the plan the table compares with (none: no run stored one)."""
    if not plan:
        return "No plan stored: the runs of this experiment did not store one (causalplan experiment plan prints one)."
    before = plan.get("spent_before") or {}
    paid = f"; ${before.get('cost_usd', 0):,.2f} was paid before it" if before.get("calls") else ""
    return (f"Planned: the plan the last run started from ({plan.get('episodes_with_llm_to_play', '?')} LLM episodes to "
            f"play{paid}, prices of {plan.get('prices_date', '?')}); expected, with the worst case in brackets, for "
            "what it still had to pay. Paid: every request the experiment's runs sent (the store's spend table).")


def spend_markdown(rows: Sequence[SpendRow], plan: Sequence[dict[str, Any]], note: str) -> str:
    from causalplan.report.tables import markdown_table

    if not rows and not plan:
        return ""
    md = "\n## LLM requests and spend\n\n"
    if rows:
        dicts = [r.as_dict() for r in rows]
        md += markdown_table([t for _, t in SPEND_COLUMNS],
                             [["–" if d.get(k) is None else _cell(k, d[k]) for k, _ in SPEND_COLUMNS] for d in dicts])
    if plan:
        md += f"\n{note}\n\n" + markdown_table([t for _, t in PLAN_COLUMNS],
                                                [[r.get(k, "–") for k, _ in PLAN_COLUMNS] for r in plan])
    return md


def _cell(key: str, value: Any) -> Any:
    return _usd(value) if key in ("cost_usd", "usd_per_episode", "usd_per_solved") else value


def spend_html(rows: Sequence[SpendRow], plan: Sequence[dict[str, Any]], note: str) -> str:
    """The report's section (empty without LLM episodes or spend)."""
    from causalplan.report.html import esc, table_html

    if not rows and not plan:
        return ""
    parts = ['<section id="spend-section"><h2 id="spend">LLM requests and spend</h2>']
    if rows:
        dicts = [{k: _cell(k, v) if v is not None else None for k, v in r.as_dict().items()} for r in rows]
        parts.append(table_html(dicts, SPEND_COLUMNS, "spend-table"))
        parts.append('<p class="muted">Paid: requests sent (not answered by the response cache); USD from the prices '
                     "the run was given; a solved episode reached its goal.</p>")
    if plan:
        parts.append(f'<h3 id="plan-vs-spent">Planned and paid</h3><p class="muted">{esc(note)}</p>')
        parts.append(table_html(plan, PLAN_COLUMNS, "plan-table"))
    return "".join(parts) + "</section>"
