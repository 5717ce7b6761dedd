"""Build the report of one experiment from its results store (and nothing else).

Writes into the output folder:
- ``cells.csv`` / ``averages.csv`` / ``comparisons.csv`` and ``report.md`` (the same tables in
  Markdown): mean reward % with 95 % intervals per planner × object × task, the average over
  objects, and the paired headline comparison (llm+hcm vs llm, pomcp+hcm vs pomcp);
- ``fig_average_TASK.{png,svg}`` (Figs. 4/6) and ``fig_heatmap_TASK.{png,svg}`` (Figs. 5/7);
- ``report.html``: one self-contained page with the figures, the tables and the decision log.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import sqlite3
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import sqlalchemy as sa
from pydantic import ValidationError
from sqlalchemy.exc import SQLAlchemyError

from causalplan.errors import ConfigError, one_line
from causalplan.experiments.store import Store
from causalplan.planners.decision_log import log_mapping
from causalplan.planners.record import EpisodeRecord, iter_beliefs
from causalplan.planners.registry import planners as registered_planners
from causalplan.redact import redact_url
from causalplan.report import figures
from causalplan.report.elicitations import llm_f1, llm_models_report
from causalplan.report.failures import failure_rows, failure_table, summarize_failures
from causalplan.report.html import axes_html, render_page
from causalplan.report.scaling import scaling_points, scaling_rows
from causalplan.report.tables import (
    TASK_ORDER,
    average_rows,
    averages,
    cell_rows,
    cells_markdown,
    compare,
    comparison_rows,
    comparisons_markdown,
    default_comparisons,
    is_llm_hcm_row,
    is_llm_row,
    markdown_table,
    md_cell,
    summarize,
    write_csv,
)


@dataclass
class ReportResult:
    out: Path
    html: Path
    files: list[Path] = field(default_factory=list)
    comparisons: list[dict[str, Any]] = field(default_factory=list)
    averages: list[dict[str, Any]] = field(default_factory=list)
    cells: list[dict[str, Any]] = field(default_factory=list)
    failures: list[dict[str, Any]] = field(default_factory=list)  # report/failures.py failure_rows
    llm_models: list[dict[str, Any]] = field(default_factory=list)  # report/elicitations.py quality_rows


def _log_row(row: dict[str, Any]) -> dict[str, Any]:
    """A stored episode for the HTML log, read through the typed record: its steps' decision logs
    as the mappings the log shows, with the belief replayed (:func:`~causalplan.planners.decision_log.log_mapping`).
    A row that is not a valid record (a damaged or crafted store) is shown as stored, escaped."""
    try:
        record = EpisodeRecord.from_row(row)
    except ValidationError:
        return row
    steps = [{**s.model_dump(mode="json"), "info": log_mapping(s, b)} for s, b in iter_beliefs(record)]
    return {**row, "trajectory": json.loads(json.dumps(steps, sort_keys=True))}  # keys in the stored (sorted) order


def _llm_records(
    st: Store, experiment_id: str, episodes: list[dict[str, Any]], sessions: list[dict[str, Any]]
) -> list[EpisodeRecord]:
    """The episodes of LLM planners with their steps, for the failure table (other episodes are not read)."""
    known = registered_planners()
    llm = [e for e in episodes if is_llm_row(e, known)]
    if not llm:
        return []
    rows = llm if episodes is sessions else st.episodes(experiment_id, keys=[e["episode_key"] for e in llm])
    records = []
    for row in rows:
        try:
            records.append(EpisodeRecord.from_row(row))
        except ValidationError:
            continue  # a damaged row: shown as stored in the log, not counted
    return records


#: The pseudo-experiment under which the report shows the assistant's sessions (episodes of kind ``assist``).
ASSIST_EXPERIMENT = "assist"


def _assist_rows(st: Store) -> list[dict[str, Any]]:
    """The assistant's sessions as episode rows (finished and ongoing), from the store's assist tables."""
    from causalplan.assist.session import session_rows
    from causalplan.assist.store import AssistStore

    return session_rows(AssistStore(st))


def _pick_experiment(st: Store, experiment: str | None) -> dict[str, Any]:
    stored = st.experiments()
    if not stored:
        raise ConfigError(f"the store {st.url} holds no experiment; run `causalplan experiment run` first")
    if experiment is None:
        if len(stored) > 1:
            names = ", ".join(e.id for e in stored)
            raise ConfigError(f"the store {st.url} holds several experiments ({names}); choose one with --experiment")
        return {"id": stored[0].id, **stored[0].config}
    for e in stored:
        if e.id == experiment:
            return {"id": e.id, **e.config}
    raise ConfigError(f"the store {st.url} has no experiment {experiment!r} ({', '.join(e.id for e in stored)})")


def _check_sqlite_store(path: Path) -> None:
    """Refuse a file that is not a results store, reading it only (opening it as a store could change it)."""
    try:
        with path.open("rb") as f:
            header = f.read(16)
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read the results store ({exc.strerror or exc})") from None
    if header != b"SQLite format 3\x00":
        raise ConfigError(f"{path}: not a causalplan results store (not an SQLite database file)")
    try:
        with contextlib.closing(sqlite3.connect(f"{path.resolve().as_uri()}?mode=ro", uri=True)) as conn:
            tables = {r[0] for r in conn.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}
    except sqlite3.Error as exc:
        if "readonly" in str(exc) and not os.access(path.parent, os.W_OK):
            raise ConfigError(f"{path}: its folder is read-only, and SQLite needs to write its -shm file beside a "
                              "WAL database to read it; copy the store to a writable folder") from None
        raise ConfigError(f"{path}: not a readable causalplan results store ({one_line(exc)})") from None
    if not {"experiments", "episodes"} <= tables:
        raise ConfigError(f"{path}: not a causalplan results store (it has no experiments table)")
    if "migrations" not in tables:  # a look-alike written by another program: never migrated (written to) here
        raise ConfigError(f"{path}: not a causalplan results store (it has no migrations table)")


@contextlib.contextmanager
def damaged_rows(store: object) -> Iterator[None]:
    """A value the store holds but cannot be read back (hand-edited JSON, a number that is text, a
    config of another shape) becomes one line naming the store, not a traceback."""
    try:
        yield
    except (ValueError, TypeError, KeyError) as exc:
        if os.environ.get("CAUSALPLAN_DEBUG"):
            raise
        tb = exc.__traceback__
        while tb is not None and tb.tb_next is not None:
            tb = tb.tb_next
        at = f" at {Path(tb.tb_frame.f_code.co_filename).name}:{tb.tb_lineno}" if tb is not None else ""
        raise ConfigError(
            f"{store}: a stored value cannot be read ({type(exc).__name__}: {one_line(exc)[:160]}{at}); the store "
            "was changed by hand or by another program, or this is a bug (CAUSALPLAN_DEBUG=1 shows the traceback)"
        ) from None


def build_report(
    store: Store | str | Path,
    out: str | Path,
    *,
    experiment: str | None = None,
    max_log_episodes: int = 400,
) -> ReportResult:
    """Tables, figures and the HTML page of one experiment of ``store``."""
    with damaged_rows(store):
        return _build_report(store, out, experiment=experiment, max_log_episodes=max_log_episodes)


def _build_report(
    store: Store | str | Path,
    out: str | Path,
    *,
    experiment: str | None = None,
    max_log_episodes: int = 400,
) -> ReportResult:
    if not isinstance(store, Store) and "://" not in str(store) and not Path(store).is_file():
        raise ConfigError(f"{store}: no such results store" + (" (it is a folder)" if Path(store).is_dir() else ""))
    if not isinstance(store, Store) and "://" not in str(store):
        _check_sqlite_store(Path(store))
    st = store if isinstance(store, Store) else Store(store, migrate=False)
    try:
        if "experiments" not in sa.inspect(st.engine).get_table_names():
            raise ConfigError(f"{store}: not a causalplan results store (it has no experiments table)")
        st.migrate()  # a store written by an earlier version is brought up to date (m003_typed_records, ...)
        # the assistant's sessions (causalplan assist / serve) are the pseudo-experiment "assist": the
        # default when the store holds no experiment, else chosen with --experiment assist
        sessions = _assist_rows(st) if experiment in (None, ASSIST_EXPERIMENT) else []
        exp: dict[str, Any]
        if sessions and (experiment == ASSIST_EXPERIMENT or not st.experiments()):
            exp, episodes = {"id": ASSIST_EXPERIMENT, "config_hash": "-", "planners": []}, sessions
        else:
            exp = _pick_experiment(st, experiment)
            episodes = st.episodes(exp["id"], with_trajectory=False)
    except (SQLAlchemyError, ValueError) as exc:  # not SQLite, or a damaged / foreign database
        reason = getattr(exc, "orig", None) or exc
        raise ConfigError(f"{store}: not a readable causalplan results store ({one_line(reason)[:200]})") from None
    if not episodes:
        raise ConfigError(f"experiment {exp['id']!r} in {st.url} has no stored episodes yet")
    out = Path(out)
    try:
        out.mkdir(parents=True, exist_ok=True)
        (out / ".causalplan-write-check").touch()
        (out / ".causalplan-write-check").unlink()
    except OSError as exc:
        raise ConfigError(f"--out {out}: cannot write the report there ({exc.strerror or exc})") from None
    stored_planners = [p["label"] for p in exp.get("planners", [])]
    planners = stored_planners + sorted({e["planner_label"] for e in episodes} - set(stored_planners))
    tasks = [t for t in TASK_ORDER if any(e["task"] == t for e in episodes)]

    cells = summarize(episodes)
    avgs = averages(cells)
    pairs = [tuple(p) for p in exp.get("comparisons") or []] or default_comparisons(exp.get("planners", []))
    comps = [c for t, b in pairs for c in compare(episodes, str(t), str(b))]
    result = ReportResult(out=out, html=out / "report.html")
    result.cells = cell_rows(cells, planners)
    result.averages = average_rows(avgs, planners)
    result.comparisons = comparison_rows(comps)

    for name, rows in (("cells", result.cells), ("averages", result.averages), ("comparisons", result.comparisons)):
        write_csv(out / f"{name}.csv", rows)
        result.files.append(out / f"{name}.csv")
    avg_md = markdown_table(
        ["task", "planner", "objects", "reward %", "95 % CI"],
        [[r["task"], r["planner"], r["objects"], f"{r['reward_pct']:.1f}",
          "–" if r["ci_low"] is None else f"[{r['ci_low']:.1f}, {r['ci_high']:.1f}]"] for r in result.averages],
    )
    headline = comparisons_markdown(result.comparisons) if comps else "No treatment/baseline pair.\n"
    md = (
        f"# Experiment {md_cell(exp['id'])} (config {md_cell(exp.get('config_hash'))})\n\n{len(episodes)} stored episodes. "
        "Reward is the paper's reward as % of the maximum achievable.\n\n"
        f"## Headline comparison\n\n{headline}\n"
        f"## Average over objects\n\n{avg_md}\n## Per planner, object and task\n\n{cells_markdown(result.cells)}"
    )
    (out / "report.md").write_text(md, encoding="utf-8")
    result.files.append(out / "report.md")

    figs: list[tuple[str, Path]] = []
    for task in tasks:
        num_a, num_h = figures.FIGURE_NUMBER[("average", task)], figures.FIGURE_NUMBER[("heatmap", task)]
        paths = figures.average_bar_chart(avgs, task, planners, out)
        figs.append((f"{task}: average reward % over objects (cf. the paper's Fig. {num_a})", paths[1]))
        result.files += paths
        paths = figures.heatmap(cells, task, planners, out)
        figs.append((f"{task}: reward % per object and planner (cf. Fig. {num_h})", paths[1]))
        result.files += paths

    # issue 11 §1: the failure class of every LLM answer, counted (the steps are read for LLM episodes only)
    fail = summarize_failures(_llm_records(st, exp["id"], episodes, sessions))
    fail_rows = failure_rows(fail)
    if fail_rows:
        write_csv(out / "failures.csv", fail_rows)
        paths = figures.failure_bars(fail, out)
        figs.append(("What the LLM's answers were: failure class per planner, LLM, object and task", paths[1]))
        result.files += [out / "failures.csv", *paths]
        md += f"\n## What the LLM got wrong\n\n{markdown_table(*failure_table(fail))}"
        (out / "report.md").write_text(md, encoding="utf-8")
    result.failures = fail_rows
    # issue 11 §2: reward and tokens per step against k (samples) per selection rule, when k varies
    scale = scaling_points(episodes)
    if scale:
        write_csv(out / "scaling.csv", scaling_rows(scale))
        result.files.append(out / "scaling.csv")
        for task in tasks:
            if any(p.task == task for p in scale):
                paths = figures.scaling_chart(scale, task, out)
                figs.append((f"{task}: reward and LLM tokens per step against k, per selection rule and object", paths[1]))
                result.files += paths

    # issue 10: per causal model, reward vs α, α × β for llm+hcm, evolving vs fixed (only the axes the store has)
    # issue 10 §3: LLM-made causal models — edge F1 etc. against the expert model beside the reward each gives
    llm_page, llm_md, result.llm_models, llm_files = llm_models_report(st, exp["id"], episodes, planners, out)
    axes_page, axes_md = _axes_report(episodes, tasks, out, result, llm_f1(result.llm_models))
    if axes_md or llm_md:
        report_md = out / "report.md"
        report_md.write_text(report_md.read_text(encoding="utf-8") + axes_md + llm_md, encoding="utf-8")
    axes_page, result.files = axes_page + llm_page, result.files + llm_files

    keys = [e["episode_key"] for e in episodes]
    if len(keys) <= max_log_episodes:
        note = f"All {len(keys)} episodes. Click one to see each step's decision."
    else:
        first_runs = [e["episode_key"] for e in episodes if e["run_index"] == 0]
        keys = first_runs[:max_log_episodes]
        note = (f"{len(keys)} of {len(episodes)} episodes (run 0 of each cell"
                + (", cut at --max-log-episodes" if len(first_runs) > max_log_episodes else "")
                + "); every episode's log is in the store.")
    rows = [e for e in episodes if e["episode_key"] in set(keys)] if episodes is sessions else st.episodes(exp["id"], keys=keys)
    logged = [_log_row(row) for row in rows] if keys else []
    order = {p: i for i, p in enumerate(planners)}
    logged.sort(key=lambda e: (e["object"], e["task"], e["fault"] or "", e["run_index"], order.get(e["planner_label"], 99)))
    provenance = dict(episodes[0]["provenance"])
    versions = {(e["provenance"].get("git_commit"), e["provenance"].get("source_sha256")) for e in episodes}
    if len(versions) > 1:
        provenance["warning"] = (f"the episodes come from {len(versions)} different source versions "
                                 "(git commit, source hash); this table shows the first episode's")
    provenance["store"] = redact_url(st.url)  # never the password of a store URL
    stored = st.experiment(exp["id"])
    provenance["experiment created"] = stored.created_at if stored else ""
    page = render_page(
        title=f"causalplan experiment {exp['id']}",
        experiment=exp,
        provenance=provenance,
        n_episodes=len(episodes),
        figures=figs,
        averages=result.averages,
        cells=result.cells,
        comparisons=result.comparisons,
        logged=logged,
        log_note=note,
        planners=planners,
        failures=result.failures,
        axes_section=axes_page,
    )
    result.html.write_text(page, encoding="utf-8")
    result.files.append(result.html)
    return result


def _axes_report(
    episodes: list[dict[str, Any]], tasks: list[str], out: Path, result: ReportResult,
    f1: dict[tuple[str, str], float] | None = None,
) -> tuple[str, str]:
    """Figures and tables of the grid axes the store has (issue 10), as an HTML section and Markdown:
    per causal model (the crowd's distribution beside the expert's), reward vs α, α × β for llm+hcm,
    reward vs episode for evolving models. Nothing for an axis the store lacks."""
    from causalplan.report.tables import axis_points, chain_points, has_axis, model_summaries, model_table_rows

    figs: list[tuple[str, Path]] = []
    md = ""
    models: list[dict[str, Any]] = []
    best_rows: list[dict[str, Any]] = []
    notes: list[str] = []
    if has_axis(episodes, "causal_model"):
        summaries = model_summaries(episodes)
        models = model_table_rows(summaries, f1)
        write_csv(out / "causal_models.csv", models)
        result.files.append(out / "causal_models.csv")
        keys = ("expert", "crowd_participants", "crowd_mean", "crowd_se", "aggregate", "ensemble", "chatgpt", "llm", "none",
                *(("llm_f1",) if f1 else ()))
        md += "\n## Per causal model\n\n" + markdown_table(
            ["task", "object", "planner", "expert %", "participants", "crowd mean %", "± SE", "aggregate %", "ensemble %",
             "ChatGPT %", "LLM-made %", "none %", *(["LLM-made F1"] if f1 else [])],
            [[r["task"], r["object"], r["planner"], *("–" if r[k] is None else r[k] for k in keys)] for r in models],
        )
        for task in tasks:
            if any(s.task == task and s.participants for s in summaries):
                paths = figures.participants_boxplot(summaries, task, out)
                figs.append((f"{task}: reward % of each crowd participant's causal model (box) and the expert's (◆)", paths[1]))
                result.files += paths
    if has_axis(episodes, "alpha"):
        points = axis_points(episodes, "alpha")
        for task in tasks:
            paths = figures.alpha_lines(points, task, out)
            figs.append((f"{task}: reward % vs α per planner (95 % CI band; other axes pooled)", paths[1]))
            result.files += paths
    if has_axis(episodes, "beta"):
        grid = axis_points(episodes, "alpha_beta")
        known = registered_planners()
        hybrid = sorted({str((e.get("axes") or {}).get("planner")) for e in episodes if is_llm_hcm_row(e, known)})
        for planner in hybrid:
            for task in tasks:
                if not any(p.task == task and p.planner == planner and p.beta is not None for p in grid):
                    continue
                paths, best = figures.alpha_beta_heatmap(grid, task, planner, out)
                figs.append((f"{task}: {planner} reward % over α × β (best cell in the title)", paths[1]))
                result.files += paths
                if best is not None:
                    best_rows.append({"task": task, "planner": planner, "alpha": best.alpha, "beta": best.beta,
                                      "episodes": best.reward.n, "reward_pct": round(best.reward.mean, 3),
                                      "ci_low": None if math.isnan(best.reward.low) else round(best.reward.low, 3),
                                      "ci_high": None if math.isnan(best.reward.high) else round(best.reward.high, 3)})
        if best_rows:
            write_csv(out / "alpha_beta_best.csv", best_rows)
            result.files.append(out / "alpha_beta_best.csv")
            md += "\n## Best α × β cell\n\n" + markdown_table(
                ["task", "planner", "α", "β", "episodes", "reward %", "95 % CI"],
                [[r["task"], r["planner"], r["alpha"], r["beta"], r["episodes"], r["reward_pct"],
                  "–" if r["ci_low"] is None else f"[{r['ci_low']:.1f}, {r['ci_high']:.1f}]"] for r in best_rows],
            )
    if has_axis(episodes, "evolve"):
        chain = chain_points(episodes)
        for task in tasks:
            paths = figures.evolve_lines(chain, task, out)
            figs.append((f"{task}: reward % vs episode index, evolving vs fixed causal models", paths[1]))
            result.files += paths
        notes.append("Evolving planners play each chain (object, task, planner, starting model) in order; the episode "
                     "index is the same (run, fault) order for every planner, so evolving and fixed lines are paired.")
    return axes_html(figs, models, best_rows, notes), md

