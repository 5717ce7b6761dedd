"""The paper's figures from summaries: average bar charts (Figs. 4, 6) and heatmaps (Figs. 5, 7).

matplotlib with the Agg backend (no display needed); every figure is written as PNG and SVG.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from causalplan.report.failures import FAILURE_CLASSES, FAILURE_COLOURS, FailureRow
from causalplan.report.tables import AverageSummary, CellSummary, object_order

FIGURE_NUMBER = {("average", "assembly"): 4, ("heatmap", "assembly"): 5,
                 ("average", "troubleshooting"): 6, ("heatmap", "troubleshooting"): 7}


def _save(fig: plt.Figure, out: Path, stem: str) -> list[Path]:
    paths = []
    for ext in ("png", "svg"):
        path = out / f"{stem}.{ext}"
        with matplotlib.rc_context({"svg.hashsalt": stem, "svg.fonttype": "none"}):
            fig.savefig(path, dpi=130 if ext == "png" else None, bbox_inches="tight", metadata=_metadata(ext))
        paths.append(path)
    plt.close(fig)
    return paths


def _metadata(ext: str) -> dict[str, str | None]:
    # no creation dates: the same store gives the same files
    return {"Date": None} if ext == "svg" else {"Software": None}


def average_bar_chart(avgs: Sequence[AverageSummary], task: str, planners: Sequence[str], out: Path) -> list[Path]:
    """Fig. 4/6 style: mean reward % over objects per planner, with 95 % intervals."""
    rows = {a.planner: a for a in avgs if a.task == task}
    labels = [p for p in planners if p in rows]
    means = np.array([rows[p].mean for p in labels])
    err_low = np.array([0.0 if math.isnan(rows[p].low) else rows[p].mean - rows[p].low for p in labels])
    err_high = np.array([0.0 if math.isnan(rows[p].high) else rows[p].high - rows[p].mean for p in labels])
    fig, ax = plt.subplots(figsize=(max(4.0, 1.1 * len(labels) + 1.5), 3.8))
    colors = plt.get_cmap("tab10")(np.arange(len(labels)) % 10)
    bars = ax.bar(labels, means, yerr=[err_low, err_high], capsize=4, color=colors, edgecolor="black", linewidth=0.5)
    for bar, m, up in zip(bars, means, err_high, strict=True):
        ax.annotate(f"{m:.1f}", (bar.get_x() + bar.get_width() / 2, max(m + up, 0)), ha="center", va="bottom",
                    xytext=(0, 3), textcoords="offset points", fontsize=8)
    n_obj = max((rows[p].objects for p in labels), default=0)
    num = FIGURE_NUMBER.get(("average", task), "")
    ax.set_title(f"{task.capitalize()}: average reward over {n_obj} object(s) (cf. Fig. {num})", fontsize=10)
    ax.set_ylabel("reward (% of maximum)")
    ax.axhline(0, color="black", linewidth=0.6)
    ax.set_ylim(min(0.0, float(np.min(means - err_low)) - 5 if len(means) else 0.0), 112)
    ax.tick_params(axis="x", labelrotation=20)
    ax.grid(axis="y", alpha=0.3)
    return _save(fig, out, f"fig_average_{task}")


def heatmap(cells: Sequence[CellSummary], task: str, planners: Sequence[str], out: Path) -> list[Path]:
    """Fig. 5/7 style: object × planner, mean reward % in each cell."""
    rows = [c for c in cells if c.task == task]
    objs = object_order([c.object for c in rows])
    cols = [p for p in planners if any(c.planner == p for c in rows)]
    grid = np.full((len(objs), len(cols)), np.nan)
    for c in rows:
        grid[objs.index(c.object), cols.index(c.planner)] = c.reward.mean
    fig, ax = plt.subplots(figsize=(max(4.0, 1.2 * len(cols) + 2.0), max(2.5, 0.55 * len(objs) + 1.4)))
    vmin = min(0.0, float(np.nanmin(grid))) if np.isfinite(grid).any() else 0.0
    im = ax.imshow(np.ma.masked_invalid(grid), cmap="RdYlGn", vmin=vmin, vmax=100.0, aspect="auto")
    ax.set_xticks(range(len(cols)), cols, rotation=20, ha="right")
    ax.set_yticks(range(len(objs)), [o.replace("_", " ") for o in objs])
    for i in range(len(objs)):
        for j in range(len(cols)):
            v = grid[i, j]
            ax.text(j, i, "–" if math.isnan(v) else f"{v:.1f}", ha="center", va="center", fontsize=8)
    num = FIGURE_NUMBER.get(("heatmap", task), "")
    ax.set_title(f"{task.capitalize()}: reward (% of maximum) per object (cf. Fig. {num})", fontsize=10)
    fig.colorbar(im, ax=ax, label="reward %", shrink=0.9)
    return _save(fig, out, f"fig_heatmap_{task}")


def failure_bars(rows: Sequence[FailureRow], out: Path, stem: str = "fig_failures") -> list[Path]:
    """Issue 11 §1: per group (planner × LLM × object × task), the share of each failure class, stacked."""
    labels = [" · ".join(v.replace("_", " ") for v in r.group.values()) for r in rows]
    fig, ax = plt.subplots(figsize=(7.5, max(2.2, 0.32 * len(rows) + 1.6)))
    left = np.zeros(len(rows))
    for cls in FAILURE_CLASSES:
        share = np.array([100.0 * r.counts[cls] / r.answers if r.answers else 0.0 for r in rows])
        ax.barh(labels, share, left=left, color=FAILURE_COLOURS[cls], edgecolor="white", linewidth=0.4, label=str(cls))
        left += share
    ax.invert_yaxis()
    ax.set_xlim(0, 100)
    ax.set_xlabel("share of answers (%)")
    ax.set_title("What the LLM's answers were (failure class of the answer each step acted on)", fontsize=10)
    ax.legend(ncol=3, fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.18 if len(rows) < 8 else -0.08), frameon=False)
    ax.tick_params(axis="y", labelsize=7)
    return _save(fig, out, stem)

