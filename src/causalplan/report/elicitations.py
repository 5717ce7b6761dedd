"""The report's table of LLM-made causal models: model quality beside the reward it gives.

For every object and task with a stored elicitation (the store's ``elicitations`` table,
:mod:`causalplan.experiments.elicitations`) and every planner that played with the elicited
model: one row for the expert model (the reference: precision = recall = F1 = Jaccard = 1) and
one per LLM-made model, with its edge precision, recall, F1 and Jaccard against the expert model
and the mean reward % (95 % CI) the planner got with it. Nothing when the store has no elicitation.
"""

from __future__ import annotations

import math
from collections import defaultdict
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

from causalplan.report.html import esc, num
from causalplan.report.stats import mean_ci
from causalplan.report.tables import TASK_ORDER, markdown_table, object_order, write_csv

#: The CSV / table columns, with the titles the HTML and Markdown tables give them.
COLUMNS = (
    ("task", "task"), ("object", "object"), ("planner", "planner"), ("causal_model", "causal model"),
    ("edges", "edges"), ("hallucinated", "hallucinated"), ("precision", "precision"), ("recall", "recall"),
    ("f1", "F1"), ("jaccard", "Jaccard"), ("episodes", "episodes"), ("reward_pct", "reward %"),
    ("ci_low", "95 % CI low"), ("ci_high", "95 % CI high"), ("vs_expert_pp", "Δ vs expert (pp)"),
)
_METRICS = ("precision", "recall", "f1", "jaccard")


def _model_of(e: dict[str, Any]) -> str:
    from causalplan.experiments.axes import axes_of

    return str(axes_of(e).get("causal_model"))


def quality_rows(
    elicitations: Sequence[dict[str, Any]], episodes: Iterable[dict[str, Any]], planners: Sequence[str] = ()
) -> list[dict[str, Any]]:
    """The table's rows (module docstring), by task, object, planner (in ``planners`` order), expert first."""
    by_cell: dict[tuple[str, str], list[dict[str, Any]]] = defaultdict(list)
    for row in elicitations:
        by_cell[(str(row["task"]), str(row["object"]))].append(row)
    rewards: dict[tuple[str, str, str, str], list[float]] = defaultdict(list)
    for e in episodes:
        if (e["task"], e["object"]) in by_cell:
            rewards[(e["task"], e["object"], e["planner_label"], _model_of(e))].append(float(e["reward_pct"]))
    order = {p: i for i, p in enumerate(planners)}
    objs = {o: i for i, o in enumerate(object_order(sorted({o for _, o in by_cell})))}
    out: list[dict[str, Any]] = []
    for task, obj in sorted(by_cell, key=lambda k: (TASK_ORDER.index(k[0]) if k[0] in TASK_ORDER else 9, objs[k[1]])):
        made = sorted(by_cell[(task, obj)], key=lambda r: (str(r["model"]), int(r["seed"])))
        labels = sorted({p for (t, o, p, m) in rewards if (t, o) == (task, obj) and any(m == r["model"] for r in made)},
                        key=lambda p: (order.get(p, len(order)), p))
        for planner in labels:
            expert_name = str(made[0]["metrics"].get("reference", "expert"))
            expert = rewards.get((task, obj, planner, expert_name), [])
            expert_mean = mean_ci(expert).mean if expert else None
            if expert:
                size = made[0]["metrics"].get("reference_size")
                out.append(_row(task, obj, planner, expert_name, size, 0, dict.fromkeys(_METRICS, 1.0), expert, None))
            for r in made:
                values = rewards.get((task, obj, planner, str(r["model"])), [])
                hallucinated = sum(len(p.get("hallucinated") or []) for p in r.get("parsed") or [])
                out.append(_row(task, obj, planner, str(r["model"]), r["metrics"].get("model_size"), hallucinated,
                                r["metrics"], values, expert_mean))
    return out


def _row(task: str, obj: str, planner: str, model: str, edges: Any, hallucinated: int, metrics: dict[str, Any],
         rewards: list[float], expert_mean: float | None) -> dict[str, Any]:
    ci = mean_ci(rewards) if rewards else None
    return {
        "task": task, "object": obj, "planner": planner, "causal_model": model, "edges": edges,
        "hallucinated": hallucinated, **{k: _round(metrics.get(k)) for k in _METRICS},
        "episodes": len(rewards),
        "reward_pct": None if ci is None else _round(ci.mean),
        "ci_low": None if ci is None else _round(ci.low), "ci_high": None if ci is None else _round(ci.high),
        "vs_expert_pp": None if ci is None or expert_mean is None else _round(ci.mean - expert_mean),
    }


def _round(x: Any) -> Any:
    if isinstance(x, float):
        return None if math.isnan(x) else round(x, 3)
    return x


def _fmt(key: str, value: Any) -> str:
    if value is None:
        return "–"
    if key in _METRICS:
        return num(value, ".2f")
    if key in ("reward_pct", "ci_low", "ci_high"):
        return num(value, ".1f")
    if key == "vs_expert_pp":
        return num(value, "+.1f")
    return num(value)


def quality_html(rows: Sequence[dict[str, Any]], elicitations: Sequence[dict[str, Any]]) -> str:
    """The HTML section (empty without rows): the table, then each elicited model's line and raw answer."""
    if not rows and not elicitations:
        return ""
    head = "".join(f"<th>{esc(title)}</th>" for _, title in COLUMNS)
    body = "".join(
        "<tr>" + "".join(
            f'<td class="num">{_fmt(k, r.get(k))}</td>' if k not in ("task", "object", "planner", "causal_model")
            else f"<td>{esc(r.get(k))}</td>" for k, _ in COLUMNS
        ) + "</tr>"
        for r in rows
    )
    answers = "".join(
        f'<details class="elicitation"><summary>{esc(e["model"])} — {esc(e["object"])} {esc(e["task"])}, seed '
        f'{num(e["seed"])}: F1 {num(e["metrics"].get("f1"), ".2f")}</summary>'
        f'<p>Model (authors\' line format): <code>{esc(e["line"] or "(empty)")}</code></p>'
        + "".join(f"<pre>{esc(str(raw)[:4000])}</pre>" for raw in e.get("raw") or []) + "</details>"
        for e in elicitations
    )
    return (
        '<section id="llm-models"><h2 id="llm-made-models">Causal models written by an LLM: quality and reward</h2>'
        '<p class="muted">Edge precision, recall, F1 and Jaccard of each LLM-made model against the expert model, '
        "beside the mean reward % each gives the planners that use it (the expert model is the reference).</p>"
        f'<div class="scroll"><table id="llm-model-table"><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table></div>'
        f"{answers}</section>"
    )


def quality_markdown(rows: Sequence[dict[str, Any]]) -> str:
    if not rows:
        return ""
    return "\n## Causal models written by an LLM\n\n" + markdown_table(
        [title for _, title in COLUMNS],
        [[("–" if r.get(k) is None else r.get(k)) for k, _ in COLUMNS] for r in rows],
    )


def llm_models_report(
    store: Any, experiment_id: str, episodes: Iterable[dict[str, Any]], planners: Sequence[str], out: Path
) -> tuple[str, str, list[dict[str, Any]], list[Path]]:
    """The section of :func:`causalplan.report.build.build_report`: (HTML, Markdown, rows, files written);
    all empty when the store has no elicitation for the experiment."""
    elicitations = store.elicitations(experiment_id)
    if not elicitations:
        return "", "", [], []
    rows = quality_rows(elicitations, episodes, planners)
    files = []
    if rows:
        write_csv(out / "llm_models.csv", rows)
        files.append(out / "llm_models.csv")
    return quality_html(rows, elicitations), quality_markdown(rows), rows, files


def llm_f1(rows: Sequence[dict[str, Any]]) -> dict[tuple[str, str], float]:
    """(task, object) -> the mean edge F1 of its LLM-made models (for the per-causal-model table's ``LLM-made F1``)."""
    seen: dict[tuple[str, str], dict[str, float]] = defaultdict(dict)
    for r in rows:
        if str(r["causal_model"]).startswith("llm:") and isinstance(r.get("f1"), int | float):
            seen[(r["task"], r["object"])][r["causal_model"]] = float(r["f1"])
    return {k: round(sum(v.values()) / len(v), 3) for k, v in seen.items()}
