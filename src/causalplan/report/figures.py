"""The paper's figures from summaries: average bar charts (Figs. 4, 6) and heatmaps (Figs. 5, 7).

matplotlib with the Agg backend (no display needed); every figure is written as PNG and SVG.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from causalplan.report.failures import FAILURE_CLASSES, FAILURE_COLOURS, FailureRow
from causalplan.report.scaling import ScalingPoint
from causalplan.report.tables import AverageSummary, AxisPoint, CellSummary, ChainPoint, ModelSummary, object_order

FIGURE_NUMBER = {("average", "assembly"): 4, ("heatmap", "assembly"): 5,
                 ("average", "troubleshooting"): 6, ("heatmap", "troubleshooting"): 7}
#: The smallest text of a figure, in points (the HTML page keeps it at least 9 CSS px wide on any screen:
#: :func:`causalplan.report.html.figure_html`).
SMALL = 8


def text_colour(rgba: Any) -> str:
    """Black or white, whichever contrasts more with a cell of colour ``rgba`` (WCAG contrast ratio of
    the relative luminances): the heat maps' values stay legible on dark cells."""
    lum = relative_luminance(rgba)
    return "black" if (lum + 0.05) / 0.05 >= 1.05 / (lum + 0.05) else "white"


def relative_luminance(rgba: Any) -> float:
    """WCAG 2 relative luminance of an sRGB colour with channels in [0, 1]."""
    def lin(c: float) -> float:
        return c / 12.92 if c <= 0.04045 else ((c + 0.055) / 1.055) ** 2.4

    r, g, b = (float(x) for x in rgba[:3])
    return 0.2126 * lin(r) + 0.7152 * lin(g) + 0.0722 * lin(b)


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


#: How the average figures name the two reference lines (and how a test finds them in the SVG).
GREEDY_REFERENCE = "greedy ceiling"
RANDOM_REFERENCE = "random play"


def average_bar_chart(
    avgs: Sequence[AverageSummary], task: str, planners: Sequence[str], out: Path,
    references: tuple[float, float] | None = None,
) -> list[Path]:
    """Fig. 4/6 style: mean reward % over objects per planner, with 95 % intervals (cut to the possible
    range, † on the value when cut) and n (objects, episodes) under each bar. ``references``: the mean over
    the same objects of greedy's (HCM prior, expert model) and random play's closed-form reward %
    (:func:`~causalplan.planners.closed_form.references`), drawn as a dashed and a dotted line."""
    rows = {a.planner: a for a in avgs if a.task == task}
    labels = [p for p in planners if p in rows]
    means = np.array([rows[p].mean for p in labels])
    err_low = np.array([0.0 if math.isnan(rows[p].low) else rows[p].mean - rows[p].low for p in labels])
    err_high = np.array([0.0 if math.isnan(rows[p].high) else rows[p].high - rows[p].mean for p in labels])
    fig, ax = plt.subplots(figsize=(max(4.0, 1.1 * len(labels) + 1.5), 4.2))
    colors = plt.get_cmap("tab10")(np.arange(len(labels)) % 10)
    ticks = [f"{p}\nn={rows[p].objects} obj, {rows[p].episodes} ep" for p in labels]
    bars = ax.bar(ticks, means, color=colors, edgecolor="black", linewidth=0.5)
    with_ci = [i for i, p in enumerate(labels) if not math.isnan(rows[p].low)]  # no cap where there is no interval
    if with_ci:
        ax.errorbar([bars[i].get_x() + bars[i].get_width() / 2 for i in with_ci], means[with_ci],
                    yerr=[err_low[with_ci], err_high[with_ci]], fmt="none", ecolor="black", capsize=4, elinewidth=1,
                    capthick=1)
    for bar, p, m, up in zip(bars, labels, means, err_high, strict=True):
        mark = "†" if rows[p].ci_clipped else ""
        note = f"\nno CI: {rows[p].missing}" if rows[p].missing else ""
        ax.annotate(f"{m:.1f}{mark}{note}", (bar.get_x() + bar.get_width() / 2, max(m + up, 0)), ha="center",
                    va="bottom", xytext=(0, 4), textcoords="offset points", fontsize=SMALL,
                    bbox={"boxstyle": "round,pad=0.15", "facecolor": "white", "edgecolor": "none", "alpha": 0.85})
    if references is not None:
        greedy, rand = references
        ax.axhline(greedy, color="#1b7837", linestyle="--", linewidth=1.1, label=f"{GREEDY_REFERENCE} {greedy:.1f}")
        ax.axhline(rand, color="#555555", linestyle=":", linewidth=1.3, label=f"{RANDOM_REFERENCE} {rand:.1f}")
        ax.legend(fontsize=SMALL, loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False)
    n_obj = max((rows[p].objects for p in labels), default=0)
    num = FIGURE_NUMBER.get(("average", task), "")
    ax.set_title(f"{task.capitalize()}: average reward over {n_obj} object{'s' if n_obj != 1 else ''} (cf. Fig. {num})",
                 fontsize=10)
    ax.set_ylabel("reward (% of maximum)")
    ax.axhline(0, color="black", linewidth=0.6)
    top = float(np.max(means + err_high)) if len(means) else 100.0
    bottom = float(np.min(means - err_low)) if len(means) else 0.0
    if references is not None:
        bottom = min(bottom, *references)
    room = 24 if any(rows[p].missing for p in labels) else 14  # the labels above the caps: one line or two
    ax.set_ylim(min(0.0, bottom - 8), max(100.0 + room - 2, top + room))  # room for the labels above the error caps
    ax.tick_params(axis="x", labelsize=SMALL)
    ax.grid(axis="y", alpha=0.3)
    return _save(fig, out, f"fig_average_{task}")


def heatmap(cells: Sequence[CellSummary], task: str, planners: Sequence[str], out: Path) -> list[Path]:
    """Fig. 5/7 style: object × planner, mean reward % and the number of episodes n in each cell."""
    rows = [c for c in cells if c.task == task]
    objs = object_order([c.object for c in rows])
    cols = [p for p in planners if any(c.planner == p for c in rows)]
    grid = np.full((len(objs), len(cols)), np.nan)
    counts = np.zeros((len(objs), len(cols)), dtype=int)
    for c in rows:
        grid[objs.index(c.object), cols.index(c.planner)] = c.reward.mean
        counts[objs.index(c.object), cols.index(c.planner)] = c.reward.n
    fig, ax = plt.subplots(figsize=(max(4.0, 1.2 * len(cols) + 2.0), max(2.5, 0.62 * len(objs) + 1.4)))
    vmin = min(0.0, float(np.nanmin(grid))) if np.isfinite(grid).any() else 0.0
    im = ax.imshow(np.ma.masked_invalid(grid), cmap="RdYlGn", vmin=vmin, vmax=100.0, aspect="auto")
    ax.set_xticks(range(len(cols)), cols, rotation=20, ha="right")
    ax.set_yticks(range(len(objs)), list(objs))  # the names as the tables write them
    for i in range(len(objs)):
        for j in range(len(cols)):
            v = grid[i, j]
            colour = "black" if math.isnan(v) else text_colour(im.cmap(im.norm(v)))
            ax.text(j, i, "–" if math.isnan(v) else f"{v:.1f}\nn={counts[i, j]}", ha="center", va="center",
                    fontsize=SMALL + 1, color=colour)
    num = FIGURE_NUMBER.get(("heatmap", task), "")
    ax.set_title(f"{task.capitalize()}: reward (% of maximum) per object (cf. Fig. {num})", fontsize=10)
    fig.colorbar(im, ax=ax, label="reward %", shrink=0.9)
    return _save(fig, out, f"fig_heatmap_{task}")


def failure_bars(rows: Sequence[FailureRow], out: Path, stem: str = "fig_failures") -> list[Path]:
    """Failure classes: per group (planner × LLM × object × task), the share of each failure class, stacked;
    n = the group's answers."""
    labels = [" · ".join(r.group.values()) + f" (n={r.answers})" for r in rows]  # the names as the table writes them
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
    # beside the bars, clear of the axis label
    ax.legend(fontsize=SMALL, loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False)
    ax.tick_params(axis="y", labelsize=SMALL)
    return _save(fig, out, stem)



def scaling_chart(points: Sequence[ScalingPoint], task: str, out: Path) -> list[Path]:
    """Inference-time scaling: per object (rows), reward % (mean ± 95 % CI) and LLM tokens per step against k,
    one line per planner × selection rule (k on a log₂ axis: 1, 2, 4, 8)."""
    rows = [p for p in points if p.task == task]
    objs = object_order(sorted({p.object for p in rows}))
    series = sorted({(p.planner, p.selection) for p in rows})
    fig, axes = plt.subplots(len(objs), 2, figsize=(9.0, 2.4 * len(objs) + 0.8), squeeze=False)
    colors = plt.get_cmap("tab10")
    for i, obj in enumerate(objs):
        ax_r, ax_t = axes[i]
        for j, (planner, rule) in enumerate(series):
            pts = sorted((p for p in rows if p.object == obj and (p.planner, p.selection) == (planner, rule)), key=lambda p: p.k)
            if not pts:
                continue
            ks = [p.k for p in pts]
            mean = np.array([p.reward.mean for p in pts])
            # no interval: NaN error (matplotlib draws no bar and no cap there, not a flat one)
            low = np.array([math.nan if math.isnan(p.reward.low) else p.reward.mean - p.reward.low for p in pts])
            high = np.array([math.nan if math.isnan(p.reward.high) else p.reward.high - p.reward.mean for p in pts])
            style = "-" if planner == "llm+hcm" else "--"
            ax_r.errorbar(ks, mean, yerr=[low, high], fmt="o" + style, color=colors(j % 10), capsize=3, markersize=3,
                          linewidth=1, label=f"{planner} {rule}")
            ax_t.plot(ks, [p.tokens_per_step for p in pts], "o" + style, color=colors(j % 10), markersize=3, linewidth=1)
        for ax in (ax_r, ax_t):
            ax.set_xscale("log", base=2)
            ax.set_xticks([1, 2, 4, 8], ["1", "2", "4", "8"])
            ax.grid(alpha=0.3)
        ax_r.set_ylabel(f"{obj}\nreward %", fontsize=SMALL)
        ax_t.set_ylabel("LLM tokens / step", fontsize=SMALL)
    axes[-1][0].set_xlabel("k (answers per step)")
    axes[-1][1].set_xlabel("k (answers per step)")
    axes[0][0].set_title(f"{task.capitalize()}: reward vs k per selection rule", fontsize=10)
    axes[0][1].set_title("cost: LLM tokens per step", fontsize=10)
    handles, labels = axes[0][0].get_legend_handles_labels()
    fig.legend(handles, labels, ncol=4, fontsize=SMALL, loc="lower center", bbox_to_anchor=(0.5, -0.02), frameon=False)
    fig.tight_layout(rect=(0, 0.06, 1, 1))
    return _save(fig, out, f"fig_scaling_{task}")


# ----- grid axes ------------------------------------------------------------------------------------
def participants_boxplot(summaries: Sequence[ModelSummary], task: str, out: Path) -> list[Path]:
    """Per object and planner: the distribution of the crowd participants' mean reward (box), the expert's (◆)."""
    rows = [s for s in summaries if s.task == task and s.participants]
    labels = [f"{s.object}\n{s.planner}\nn={len(s.participants)}" for s in rows]
    fig, ax = plt.subplots(figsize=(max(4.5, 0.9 * len(rows) + 1.5), 4.2))
    if rows:
        ax.boxplot([list(s.participants.values()) for s in rows], positions=range(len(rows)), widths=0.55,
                   showmeans=True, meanprops={"marker": "o", "markerfacecolor": "white", "markeredgecolor": "black"})
        for i, s in enumerate(rows):
            if "expert" in s.others:
                ax.plot([i + 0.38], [s.others["expert"].mean], marker="D", color="tab:red", linestyle="none",
                        label="expert model" if i == 0 else None)
        ax.set_xticks(range(len(rows)), labels, fontsize=SMALL)
        ax.legend(fontsize=SMALL, loc="lower right")
    ax.set_ylabel("reward (% of maximum), per participant")
    ax.set_title(f"{task.capitalize()}: one box per object and planner over the crowd's causal models", fontsize=10)
    ax.grid(axis="y", alpha=0.3)
    return _save(fig, out, f"fig_participants_{task}")


def alpha_lines(points: Sequence[AxisPoint], task: str, out: Path) -> list[Path]:
    """Reward vs α, one line per planner, with its 95 % interval as a band."""
    rows = [p for p in points if p.task == task]
    fig, ax = plt.subplots(figsize=(5.5, 3.8))
    for k, planner in enumerate(sorted({p.planner for p in rows})):
        line = sorted((p for p in rows if p.planner == planner), key=lambda p: float(p.alpha))
        if len(line) < 2:
            continue
        x = np.array([float(p.alpha) for p in line])
        m = np.array([p.reward.mean for p in line])
        low = np.array([p.reward.mean if math.isnan(p.reward.low) else p.reward.low for p in line])
        high = np.array([p.reward.mean if math.isnan(p.reward.high) else p.reward.high for p in line])
        color = plt.get_cmap("tab10")(k % 10)
        ax.plot(x, m, marker="o", color=color, label=planner)
        ax.fill_between(x, low, high, color=color, alpha=0.18, linewidth=0)
    ax.set_xlabel("α (prior belief in the causal model's attributes)")
    ax.set_ylabel("reward (% of maximum)")
    ax.set_title(f"{task.capitalize()}: reward vs α (95 % CI bands)", fontsize=10)
    ax.set_ylim(top=110)
    ax.legend(fontsize=SMALL, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    ax.grid(alpha=0.3)
    return _save(fig, out, f"fig_alpha_{task}")


def _beta_order(values: Sequence[Any]) -> list[Any]:
    numbers = sorted(v for v in set(values) if isinstance(v, int | float))
    return numbers + sorted({str(v) for v in values if not isinstance(v, int | float)})


def alpha_beta_heatmap(
    points: Sequence[AxisPoint], task: str, planner: str, out: Path
) -> tuple[list[Path], AxisPoint | None]:
    """Mean reward over α × β for ``planner``; the title names the best cell and its 95 % interval."""
    rows = [p for p in points if p.task == task and p.planner == planner and p.beta is not None]
    alphas = sorted({float(p.alpha) for p in rows})
    betas = _beta_order([p.beta for p in rows])
    grid = np.full((len(alphas), len(betas)), np.nan)
    counts = np.zeros((len(alphas), len(betas)), dtype=int)
    for p in rows:
        column = betas.index(p.beta if isinstance(p.beta, int | float) else str(p.beta))
        grid[alphas.index(float(p.alpha)), column] = p.reward.mean
        counts[alphas.index(float(p.alpha)), column] = p.reward.n
    best = max(rows, key=lambda p: p.reward.mean, default=None)
    fig, ax = plt.subplots(figsize=(max(4.5, 0.8 * len(betas) + 2.5), max(3.0, 0.5 * len(alphas) + 1.6)))
    im = ax.imshow(np.ma.masked_invalid(grid), cmap="RdYlGn", vmin=min(0.0, float(np.nanmin(grid))) if rows else 0.0,
                   vmax=100.0, aspect="auto", origin="lower")
    ax.set_xticks(range(len(betas)), [f"{b:g}" if isinstance(b, float) else str(b) for b in betas])
    ax.set_yticks(range(len(alphas)), [f"{a:g}" for a in alphas])
    for i in range(len(alphas)):
        for j in range(len(betas)):
            v = grid[i, j]
            colour = "black" if math.isnan(v) else text_colour(im.cmap(im.norm(v)))
            ax.text(j, i, "–" if math.isnan(v) else f"{v:.0f}\nn={counts[i, j]}", ha="center", va="center",
                    fontsize=SMALL, color=colour)
    ax.set_xlabel("β")
    ax.set_ylabel("α")
    title = f"{task.capitalize()}: {planner} reward % over α × β"
    if best is not None:
        ci = "" if math.isnan(best.reward.low) else f" [{best.reward.low:.1f}, {best.reward.high:.1f}]"
        title += f"\nbest α={best.alpha:g} β={best.beta}: {best.reward.mean:.1f}{ci}"
    ax.set_title(title, fontsize=9)
    fig.colorbar(im, ax=ax, label="reward %", shrink=0.9)
    return _save(fig, out, f"fig_alpha_beta_{task}"), best


def evolve_lines(points: Sequence[ChainPoint], task: str, out: Path) -> list[Path]:
    """Reward vs episode index: evolving planners (solid) and fixed ones (dashed), by starting causal model."""
    rows = [p for p in points if p.task == task]
    fig, ax = plt.subplots(figsize=(6.0, 3.9))
    lines = sorted({(p.line, p.evolve) for p in rows}, key=lambda x: (not x[1], x[0]))
    for k, (line, evolve) in enumerate(lines):
        pts = sorted((p for p in rows if p.line == line and p.evolve == evolve), key=lambda p: p.index)
        x = np.array([p.index + 1 for p in pts])
        m = np.array([p.reward.mean for p in pts])
        color = plt.get_cmap("tab10")(k % 10)
        ax.plot(x, m, linestyle="-" if evolve else "--", marker="." if len(pts) < 40 else None, color=color,
                label=f"{line} ({'evolving' if evolve else 'fixed'})")
        low = np.array([p.reward.mean if math.isnan(p.reward.low) else p.reward.low for p in pts])
        high = np.array([p.reward.mean if math.isnan(p.reward.high) else p.reward.high for p in pts])
        ax.fill_between(x, low, high, color=color, alpha=0.12, linewidth=0)
    ax.set_xlabel("episode of the chain (1 = first)")
    ax.set_ylabel("reward (% of maximum)")
    ax.set_title(f"{task.capitalize()}: reward vs episode, evolving vs fixed causal models", fontsize=10)
    ax.set_ylim(top=110)
    ax.legend(fontsize=SMALL, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    ax.grid(alpha=0.3)
    return _save(fig, out, f"fig_evolve_{task}")
