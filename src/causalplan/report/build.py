"""Build the report of one experiment from its results store (and nothing else).

Writes into the output folder:
- ``cells.csv`` / ``averages.csv`` / ``comparisons.csv`` and ``report.md`` (the same tables in
  Markdown): mean reward % with 95 % intervals per planner × object × task, the average over
  objects, and the paired headline comparison (llm+hcm vs llm, pomcp+hcm vs pomcp);
- ``fig_average_TASK.{png,svg}`` (Figs. 4/6) and ``fig_heatmap_TASK.{png,svg}`` (Figs. 5/7);
- ``report.html``: one self-contained page with the figures, the tables and the decision log.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pydantic import ValidationError

from causalplan.errors import CausalplanError, ConfigError
from causalplan.experiments.progress import grid_line, grid_size
from causalplan.experiments.store import Store
from causalplan.objects import CATALOGUE, ObjectModel, load_object
from causalplan.planners.closed_form import references
from causalplan.planners.decision_log import log_mapping
from causalplan.planners.record import EpisodeRecord, iter_beliefs
from causalplan.pomdp.belief import DEFAULT_ALPHA
from causalplan.redact import redact_url
from causalplan.report import figures
from causalplan.report.elicitations import llm_f1, llm_models_report
from causalplan.report.failures import failure_rows, failure_table, summarize_failures
from causalplan.report.html import REWARD_DOCS, axes_html, render_page
from causalplan.report.scaling import scaling_rows
from causalplan.report.scan import ROW_COLUMNS, Scan, scan
from causalplan.report.source import damaged_rows, open_store, pick_experiment, readable, readable_rows
from causalplan.report.tables import (
    CLIPPED_NOTE,
    TASK_ORDER,
    AverageSummary,
    CellSummary,
    average_rows,
    averages,
    cell_rows,
    cells_markdown,
    ci_text,
    comparison_rows,
    comparisons_markdown,
    default_comparisons,
    markdown_table,
    md_cell,
    object_order,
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


#: The pseudo-experiment under which the report shows the assistant's sessions (episodes of kind ``assist``).
ASSIST_EXPERIMENT = "assist"

#: Reads the assistant's sessions of a store as episode rows (finished and ongoing). The report does not
#: import the assistant (it sits above the report): ``causalplan report`` passes
#: :func:`causalplan.assist.session.session_rows` over the store's assist tables.
SessionRows = Callable[[Store], list[dict[str, Any]]]
#: The status a session row's provenance carries while the person has not finished it.
ONGOING_SESSION = "ongoing"


def finished_sessions(rows: list[dict[str, Any]]) -> tuple[list[dict[str, Any]], int]:
    """The sessions a person finished (solved, or nothing left to suggest), and how many are left out: an
    ongoing one — started and left, maybe never answered — is no episode, and would count as a 0 %
    unsolved one."""
    done = [r for r in rows if (r.get("provenance") or {}).get("status") != ONGOING_SESSION]
    return done, len(rows) - len(done)


@dataclass
class _Build:
    """What the steps of :func:`build_report` share: the store, the experiment and the pass over its episodes
    (:class:`~causalplan.report.scan.Scan`; the rows are not kept), the output folder, and what has been written
    so far."""

    st: Store
    exp: dict[str, Any]
    scan: Scan
    sessions: list[dict[str, Any]]  # the assistant's sessions, when they are the episodes shown
    out: Path
    result: ReportResult
    pairs: list[tuple[str, str]]  # the paired comparisons (treatment, baseline)
    left_out: int = 0  # the assistant's unfinished sessions, not counted
    planners: list[str] = field(default_factory=list)
    tasks: list[str] = field(default_factory=list)
    cells: list[CellSummary] = field(default_factory=list)
    avgs: list[AverageSummary] = field(default_factory=list)
    figs: list[tuple[str, Path]] = field(default_factory=list)
    md: str = ""

    @property
    def of_sessions(self) -> bool:
        return self.exp["id"] == ASSIST_EXPERIMENT and bool(self.sessions)

    def rows(self, keys: list[str]) -> list[dict[str, Any]]:
        """The stored rows (with their steps) of the episodes ``keys``."""
        if self.of_sessions:
            wanted = set(keys)
            return [e for e in self.sessions if e["episode_key"] in wanted]
        return self.st.episodes(self.exp["id"], keys=keys)

    def stream(self) -> Iterator[dict[str, Any]]:
        """The episodes again, one row at a time (without their steps), for a section that needs a pass of its own."""
        if self.of_sessions:
            return iter(self.sessions)
        return readable_rows(redact_url(self.st.url), self.st.stream_episodes(self.exp["id"], ROW_COLUMNS))


def build_report(
    store: Store | str | Path,
    out: str | Path,
    *,
    experiment: str | None = None,
    max_log_episodes: int = 400,
    sessions: SessionRows | None = None,
) -> ReportResult:
    """Tables, figures and the HTML page of one experiment of ``store``.

    ``sessions``: how to read the assistant's sessions (:data:`SessionRows`); with it they are the
    pseudo-experiment ``assist``, the default when the store holds no experiment."""
    with damaged_rows(store):
        b = _open(store, out, experiment, sessions, max_log_episodes)
        _write_tables(b)
        _main_figures(b)
        _failures(b)
        _scaling(b)
        axes_page = _axes_and_llm_models(b) + _spend(b)
        logged, note = _decision_log(b, max_log_episodes)
        page = render_page(
            title=f"causalplan experiment {b.exp['id']}",
            experiment=b.exp,
            provenance=_provenance(b),
            n_episodes=b.scan.n,
            figures=b.figs,
            averages=b.result.averages,
            cells=b.result.cells,
            comparisons=b.result.comparisons,
            logged=logged,
            log_note=note,
            planners=b.planners,
            failures=b.result.failures,
            axes_section=axes_page,
            grid_total=_grid_total(b),
            left_out=_left_out_words(b),
        )
        b.result.html.write_text(page, encoding="utf-8")
        b.result.files.append(b.result.html)
        return b.result


def _open(store: Store | str | Path, out: str | Path, experiment: str | None, read_sessions: SessionRows | None,
          max_log_episodes: int) -> _Build:
    """The store, the chosen experiment (or the assistant's sessions) and the pass over its episodes; the output
    folder, writable."""
    st = open_store(store)
    with readable(store):
        # the assistant's sessions (causalplan assist / serve) are the pseudo-experiment "assist": the
        # default when the store holds no experiment, else chosen with --experiment assist
        wanted = read_sessions is not None and experiment in (None, ASSIST_EXPERIMENT)
        every = read_sessions(st) if read_sessions is not None and wanted else []
        sessions, left_out = finished_sessions(every)
        exp: dict[str, Any]
        if every and (experiment == ASSIST_EXPERIMENT or not st.experiments()):
            exp = {"id": ASSIST_EXPERIMENT, "config_hash": "-", "planners": []}
            rows: Iterable[dict[str, Any]] = sessions
        else:
            exp = pick_experiment(st, experiment)
            rows, sessions, left_out = st.stream_episodes(exp["id"], ROW_COLUMNS), [], 0
        pairs = [(str(t), str(base)) for t, base in exp.get("comparisons") or []] or default_comparisons(
            exp.get("planners", []))
    scanned = scan(readable_rows(store, rows), {label for pair in pairs for label in pair}, max_log_episodes)
    if not scanned.n:
        if left_out:
            raise ConfigError(f"the assistant's sessions in {st.url}: none is finished yet ({left_out} unfinished, "
                              "which the report leaves out)")
        raise ConfigError(f"experiment {exp['id']!r} in {st.url} has no stored episodes yet")
    out = Path(out)
    try:
        out.mkdir(parents=True, exist_ok=True)
        (out / ".causalplan-write-check").touch()
        (out / ".causalplan-write-check").unlink()
    except OSError as exc:
        raise ConfigError(f"--out {out}: cannot write the report there ({exc.strerror or exc})") from None
    b = _Build(st, exp, scanned, sessions, out, ReportResult(out=out, html=out / "report.html"), pairs, left_out)
    stored_planners = [p["label"] for p in exp.get("planners", [])]
    b.planners = stored_planners + sorted(scanned.labels - set(stored_planners))
    b.tasks = [t for t in TASK_ORDER if t in scanned.tasks]
    return b


def _left_out_words(b: _Build) -> str:
    """``2 unfinished sessions are left out …`` (the assistant's sessions), or ``""``."""
    if not b.left_out:
        return ""
    many = "s are" if b.left_out != 1 else " is"
    return (f"{b.left_out} unfinished session{many} left out (started and not finished: not an episode); "
            f"{b.scan.n} finished counted.")


def _grid_total(b: _Build) -> int | None:
    """The grid's size, so that a partial grid says so at the top (None: the assistant's sessions, or unknown)."""
    return None if b.of_sessions or b.exp["id"] == ASSIST_EXPERIMENT else grid_size(b.exp)


def _write_tables(b: _Build) -> None:
    """The cells, averages and paired comparisons: CSV files and the start of ``report.md``."""
    cells = b.cells = b.scan.cells.summaries()
    b.avgs = averages(cells)
    comps = [c for t, base in b.pairs for c in b.scan.pairs.compare(t, base)]
    result = b.result
    result.cells = cell_rows(cells, b.planners)
    result.averages = average_rows(b.avgs, b.planners)
    result.comparisons = comparison_rows(comps)

    for name, rows in (("cells", result.cells), ("averages", result.averages), ("comparisons", result.comparisons)):
        write_csv(b.out / f"{name}.csv", rows)
        result.files.append(b.out / f"{name}.csv")
    avg_md = markdown_table(
        ["task", "planner", "objects", "episodes", "reward %", "95 % CI"],
        [[r["task"], r["planner"], r["objects"], r["episodes"], f"{r['reward_pct']:.1f}", ci_text(r)]
         for r in result.averages],
    ) + (f"\n{CLIPPED_NOTE}\n" if any(r["ci_clipped"] for r in result.averages) else "")
    headline = comparisons_markdown(result.comparisons) if comps else "No treatment/baseline pair.\n"
    b.md = (
        f"# Experiment {md_cell(b.exp['id'])} (config {md_cell(b.exp.get('config_hash'))})\n\n"
        f"{grid_line(b.scan.n, _grid_total(b))}. Reward is the paper's reward as % of the maximum achievable "
        f"(the project's {REWARD_DOCS}).{(' ' + _left_out_words(b)) if b.left_out else ''}\n\n"
        f"## Headline comparison\n\n{headline}\n"
        f"## Average over objects\n\n{avg_md}\n## Per planner, object and task\n\n{cells_markdown(result.cells)}"
    )
    _write_md(b)
    result.files.append(b.out / "report.md")


def _write_md(b: _Build) -> None:
    (b.out / "report.md").write_text(b.md, encoding="utf-8")


def _main_figures(b: _Build) -> None:
    """Figs. 4/6 (average over objects, with the greedy and random reference lines) and 5/7 (per object) of each task."""
    for task in b.tasks:
        num_a, num_h = figures.FIGURE_NUMBER[("average", task)], figures.FIGURE_NUMBER[("heatmap", task)]
        refs = _references(b, task)
        paths = figures.average_bar_chart(b.avgs, task, b.planners, b.out, refs)
        lines = (f" Dashed: the {figures.GREEDY_REFERENCE} (greedy with the expert causal model, α = {DEFAULT_ALPHA:g}); "
                 f"dotted: {figures.RANDOM_REFERENCE} — closed-form expected reward % over the same objects and fault "
                 "locations (`causalplan references` prints them for every fault location)." if refs is not None else
                 " No reference lines: an object of this task is not in the catalogue nor a loadable file.")
        clipped = " † marks an interval cut to the possible range." if any(
            a.ci_clipped for a in b.avgs if a.task == task) else ""
        missing = " No error bar where there is none: an object with one episode, or no spread." if any(
            a.missing for a in b.avgs if a.task == task) else ""
        b.figs.append((f"{task}: average reward % over objects (cf. the paper's Fig. {num_a}). Error bars: 95 % interval "
                       "of the mean over objects, the t interval of √(Σ se²)/K with Welch–Satterthwaite degrees of "
                       "freedom (se: each object's standard error over its episodes; one object: its own t interval), "
                       f"cut to the possible range.{clipped}{missing}{lines} n: objects and episodes per bar.", paths[1]))
        b.result.files += paths
        paths = figures.heatmap(b.cells, task, b.planners, b.out)
        b.figs.append((f"{task}: mean reward % per object and planner (cf. Fig. {num_h}); n: episodes per cell "
                       "(every fault location and run pooled).", paths[1]))
        b.result.files += paths


def _references(b: _Build, task: str) -> tuple[float, float] | None:
    """The closed-form greedy (HCM prior, expert model) and random reward % of ``task``, averaged over the objects of
    its cells as the average figure averages them, each over the fault locations its episodes played
    (:func:`~causalplan.planners.closed_form.references`); None when an object cannot be loaded (a file that is gone)."""
    names = object_order(sorted({c.object for c in b.cells if c.task == task}))
    files = [str(o) for o in b.exp.get("objects") or [] if isinstance(o, str) and o not in CATALOGUE]
    greedy, rand = [], []
    for name in names:
        obj = _load(name, files)
        if obj is None:
            return None
        played = sorted(b.scan.faults.get((task, name), ()))
        try:
            ref = references(obj, task, faults=played or None)
        except CausalplanError:  # a fault the object (changed since) no longer has
            return None
        greedy.append(ref.greedy.reward_pct)
        rand.append(ref.random.reward_pct)
    return (sum(greedy) / len(greedy), sum(rand) / len(rand)) if names else None


def _load(name: str, files: list[str]) -> ObjectModel | None:
    """The object ``name`` of the catalogue, or of one of the config's object files that still loads."""
    candidates = [name] if name in CATALOGUE else files
    for candidate in candidates:
        try:
            obj = load_object(candidate)
        except (CausalplanError, OSError):
            continue
        if obj.name == name:
            return obj
    return None


def _failures(b: _Build) -> None:
    """The failure class of every LLM answer, counted (the steps are read for LLM episodes only)."""
    fail = summarize_failures(_llm_records(b))
    fail_rows = failure_rows(fail)
    if fail_rows:
        write_csv(b.out / "failures.csv", fail_rows)
        paths = figures.failure_bars(fail, b.out)
        b.figs.append(("What the LLM's answers were: failure class per planner, LLM, object and task", paths[1]))
        b.result.files += [b.out / "failures.csv", *paths]
        b.md += f"\n## What the LLM got wrong\n\n{markdown_table(*failure_table(fail))}"
        if fallbacks := sum(r.beta_fallbacks for r in fail):  # β fell back to 0.7: never shown as β from logprobs
            b.md += f"\nβ was the fallback 0.7, not the answer's logprobs, on {fallbacks} step(s) (logprobs_fallback).\n"
        _write_md(b)
    b.result.failures = fail_rows


#: LLM episodes read with their steps at a time (the failure and spend tables read them in such batches).
LLM_BATCH = 500


def _llm_records(b: _Build) -> Iterator[EpisodeRecord]:
    """The episodes of LLM planners with their steps, for the failure and spend tables, :data:`LLM_BATCH` at a
    time (other episodes are not read)."""
    keys = b.scan.llm_keys
    for i in range(0, len(keys), LLM_BATCH):
        for row in b.rows(keys[i : i + LLM_BATCH]):
            try:
                yield EpisodeRecord.from_row(row)
            except ValidationError:
                continue  # a damaged row: shown as stored in the log, not counted


def _spend(b: _Build) -> str:
    """LLM requests, tokens and USD per planner × model, and the plan's estimate beside what was paid
    (:mod:`causalplan.report.spend`): ``spend.csv``, a Markdown section; returns the HTML section."""
    from causalplan.report.spend import plan_note, plan_rows, spend_html, spend_markdown, spend_rows

    rows = spend_rows(_llm_records(b))
    plan, paid = (None, {}) if b.of_sessions else (b.st.latest_plan(b.exp["id"]), b.st.spend_by_model(b.exp["id"]))
    planned = plan_rows(plan, paid) if plan or paid else []
    if rows:
        write_csv(b.out / "spend.csv", [r.as_dict() for r in rows])
        b.result.files.append(b.out / "spend.csv")
    md = spend_markdown(rows, planned, plan_note(plan))
    if md:
        b.md += md
        _write_md(b)
    return spend_html(rows, planned, plan_note(plan))


def _scaling(b: _Build) -> None:
    """Inference-time scaling: reward and tokens per step against k (samples) per selection rule, when k varies."""
    scale = b.scan.scaling.points()
    if not scale:
        return
    write_csv(b.out / "scaling.csv", scaling_rows(scale))
    b.result.files.append(b.out / "scaling.csv")
    for task in b.tasks:
        if any(p.task == task for p in scale):
            paths = figures.scaling_chart(scale, task, b.out)
            b.figs.append((f"{task}: reward and LLM tokens per step against k, per selection rule and object. Error bars: "
                           "95 % t interval of the mean over the point's episodes, cut to the possible range.", paths[1]))
            b.result.files += paths


def _axes_and_llm_models(b: _Build) -> str:
    """The grid axes: per causal model, reward vs α, α × β for llm+hcm, evolving vs fixed (only the axes the store
    has); §3: LLM-made causal models — edge F1 etc. against the expert model beside the reward each gives.
    Returns the HTML section; the Markdown goes to ``report.md``."""
    llm_page, llm_md, b.result.llm_models, llm_files = llm_models_report(b.st, b.exp["id"], b.stream(), b.planners, b.out)
    axes_page, axes_md = _axes_report(b, llm_f1(b.result.llm_models))
    if axes_md or llm_md:
        b.md += axes_md + llm_md
        _write_md(b)
    b.result.files += llm_files
    return axes_page + llm_page


def _decision_log(b: _Build, max_log_episodes: int) -> tuple[list[dict[str, Any]], str]:
    """The episodes whose decision log the page shows (all, or run 0 of each cell up to the limit), and the note saying which."""
    n = b.scan.n
    if n <= max_log_episodes:
        keys = b.scan.keys
        note = f"All {len(keys)} episodes. Click one to see each step's decision."
    else:
        first_runs = b.scan.first_runs  # at most max_log_episodes + 1
        keys = first_runs[:max_log_episodes]
        note = (f"{len(keys)} of {n} episodes (run 0 of each cell"
                + (", cut at --max-log-episodes" if len(first_runs) > max_log_episodes else "")
                + "); every episode's log is in the store.")
    logged = [_log_row(row) for row in b.rows(keys)] if keys else []
    order = {p: i for i, p in enumerate(b.planners)}
    logged.sort(key=lambda e: (e["object"], e["task"], e["fault"] or "", e["run_index"], order.get(e["planner_label"], 99)))
    return logged, note


def _provenance(b: _Build) -> dict[str, Any]:
    """The first episode's provenance (a warning when the episodes come from several source versions, or used several
    versions of one plugin), the store and when the experiment was created."""
    st = b.st
    provenance = dict(b.scan.first_provenance or {})
    versions = b.scan.versions
    warnings = []
    if len(versions) > 1:
        warnings.append(f"the episodes come from {len(versions)} different source versions "
                        "(git commit, source hash); this table shows the first episode's")
    mixed = {name: sorted(v) for name, v in sorted(b.scan.plugins.items()) if len(v) > 1}
    if mixed:  # a study resumed after a plugin was upgraded: its config hash is the same, its episodes are not
        warnings.append("the episodes used several versions of a plugin (" +
                        "; ".join(f"{name} {', '.join(v)}" for name, v in mixed.items()) + ")")
    if warnings:
        provenance["warning"] = "; ".join(warnings)
    provenance["store"] = redact_url(st.url)  # never the password of a store URL
    stored = st.experiment(b.exp["id"])
    provenance["experiment created"] = stored.created_at if stored else ""
    return provenance


def _axes_report(b: _Build, f1: dict[tuple[str, str], float] | None = None) -> tuple[str, str]:
    """Figures and tables of the grid axes the store has, as an HTML section and Markdown:
    per causal model (the crowd's distribution beside the expert's), reward vs α, α × β for llm+hcm,
    reward vs episode for evolving models. Nothing for an axis the store lacks (the axes the store has are summed
    in one more pass over its episodes: :meth:`_Build.stream`)."""
    from causalplan.report.tables import AxisGroups, ChainGroups, ModelGroups, fed, model_table_rows

    tasks, out, result, has_axis = b.tasks, b.out, b.result, b.scan.axes.has
    models_of, alpha_of, grid_of, chain_of = ModelGroups(), AxisGroups("alpha"), AxisGroups("alpha_beta"), ChainGroups()
    wanted = [acc for axis, acc in (("causal_model", models_of), ("alpha", alpha_of), ("beta", grid_of),
                                    ("evolve", chain_of)) if has_axis(axis)]
    if wanted:
        fed(_Each(wanted), b.stream())

    figs: list[tuple[str, Path]] = []
    md = ""
    models: list[dict[str, Any]] = []
    best_rows: list[dict[str, Any]] = []
    notes: list[str] = []
    if has_axis("causal_model"):
        summaries = models_of.summaries()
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
    if has_axis("alpha"):
        points = alpha_of.points()
        for task in tasks:
            paths = figures.alpha_lines(points, task, out)
            figs.append((f"{task}: reward % vs α per planner (band: 95 % t interval of the mean, cut to the possible range; "
                         "other axes pooled)", paths[1]))
            result.files += paths
    if has_axis("beta"):
        grid = grid_of.points()
        for planner in sorted(b.scan.hybrid):
            for task in tasks:
                if not any(p.task == task and p.planner == planner and p.beta is not None for p in grid):
                    continue
                paths, best = figures.alpha_beta_heatmap(grid, task, planner, out)
                figs.append((f"{task}: {planner} reward % over α × β (best cell in the title); n: episodes per cell",
                             paths[1]))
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
    if has_axis("evolve"):
        chain = chain_of.points()
        for task in tasks:
            paths = figures.evolve_lines(chain, task, out)
            figs.append((f"{task}: reward % vs episode index, evolving vs fixed causal models (band: 95 % t interval "
                         "of the mean, cut to the possible range)", paths[1]))
            result.files += paths
        notes.append("Evolving planners play each chain (object, task, planner, starting model) in order; the episode "
                     "index is the same (run, fault) order for every planner, so evolving and fixed lines are paired.")
    return axes_html(figs, models, best_rows, notes), md



class _Each:
    """Several accumulators fed by one pass (:func:`~causalplan.report.tables.fed`)."""

    def __init__(self, accs: list[Any]) -> None:
        self.accs = accs

    def add(self, e: Mapping[str, Any]) -> None:
        for acc in self.accs:
            acc.add(e)
