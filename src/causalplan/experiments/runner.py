"""Run an experiment into a store: skip what is stored, play the rest, commit as they finish.

Resuming is the same command: the episodes already in the store (same experiment id and
config hash) are skipped, without building the specs of the stored ones (:func:`~causalplan.experiments.grid.pending`).
Finished episodes are written by this process only (workers return records), in batches: one transaction that also
releases their leases, by the lease source's background thread, once the oldest has waited the store's ``flush_s``
(half a second by default) and a few are waiting, or has waited eight times as long
(:meth:`~causalplan.experiments.leasing.LeaseSource.finished`); so a run killed with SIGKILL loses at most the
episodes in flight and those of the last few seconds; an interrupt or an error stores them first.

Several runs of one experiment on one store (processes, or machines sharing a database)
share the grid: an episode is claimed (a lease, :meth:`Store.claim`) before it is played, in
batches sized to the executor's free slots, so two runs finish a grid in about half the time
and none plays an episode another has claimed. A background thread refreshes this run's
heartbeat; the leases of a run that died are claimed again: at once when it ran on this host (its
pid is gone), else once its heartbeat is older than the store's ``lease_stale_s`` on the database's
clock. A run returns when every episode of the grid is stored, waiting for the episodes other runs
are still playing.

A transient database fault (a lost connection, a server restart) is waited out by the store, up to
its ``retry_s``; the run goes on where it was. Past that the run stops (:class:`StoreUnavailableError`,
one line), its workers end, and it releases its leases if the database lets it.

An interrupt (KeyboardInterrupt: Ctrl-C, or a signal a caller turns into one, as the CLI does
with SIGTERM) stops the run where it is: the stored episodes stay, the executor ends its
workers (within seconds: it does not wait for the episodes in flight) and every lease of this run
is released, then the interrupt goes on to the caller. That cleanup is not cut short by a second
Ctrl-C: in the main thread SIGINT and SIGTERM are held back while it runs
(:func:`~causalplan.experiments.executors.deferred_signals`; one that arrives during the cleanup
after the first is dropped, one during the cleanup of a run that ended normally is raised after it).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from rich.console import Console
from rich.markup import escape as rich_escape
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    ProgressColumn,
    TextColumn,
    TimeElapsedColumn,
)
from rich.text import Text

from causalplan.experiments.budget import BUDGET_STOP, LLMContext, check_prices, grid_llms, install_context, uninstall_context
from causalplan.experiments.chains import make_source  # chains of evolving planners play in order
from causalplan.experiments.config import Experiment, load_config
from causalplan.experiments.elicitations import stored_grid_models
from causalplan.experiments.eta import CostEstimate, EtaEstimate
from causalplan.experiments.executors import Executor, deferred_signals, make_executor
from causalplan.experiments.grid import EpisodeSpec, expand, pending
from causalplan.experiments.leasing import one_attempt
from causalplan.experiments.store import Store, StoreOptions
from causalplan.llm.meter import Meter, Spend
from causalplan.llm.pricing import PriceTable, usd
from causalplan.planners.record import row_usage
from causalplan.run_options import DEFAULT_BUDGET, DEFAULT_RUN_OPTIONS, BudgetOptions, RateOptions, RunOptions
from causalplan.untrusted import printable

log = logging.getLogger("causalplan.experiments")


@dataclass
class RunSummary:
    experiment: str
    config_hash: str
    store: str
    total: int
    skipped: int
    played: int
    by_others: int = 0  # episodes of this run's to-do list that another run on the store played
    prompt_tokens: int = 0
    completion_tokens: int = 0
    wall_s: float = 0.0
    planner_s: float = 0.0
    llm_s: float = 0.0
    episode_s: float = 0.0
    by_planner: dict[str, int] = field(default_factory=dict)
    #: episodes that could not be played (their worker or node died on every try): (key, reason); a rerun plays them
    failed: list[tuple[str, str]] = field(default_factory=list)

    #: what this run's LLM requests paid (every process of the run; the ledger's difference over the run) and
    #: what the response cache served without a request (tokens of hits and of identical requests in flight)
    paid: Spend = field(default_factory=Spend)
    cached_tokens: int = 0
    cached_calls: int = 0
    #: the experiment's spend on its store before and after this run (every run of it)
    spend_before: Spend = field(default_factory=Spend)
    spend_total: Spend = field(default_factory=Spend)
    #: why the run stopped early because of its budget (None: it did not); the episodes left are for a rerun
    budget_stop: str | None = None

    @property
    def tokens(self) -> int:
        return self.prompt_tokens + self.completion_tokens


def run_experiment(
    experiment: Experiment | str | Path,
    store: Store | str | Path,
    *,
    executor: str | Executor = "local",
    workers: int | None = None,
    llm_concurrency: int = 4,
    progress: bool = True,
    console: Console | None = None,
    limit: int | None = None,
    on_record: Callable[[EpisodeSpec, dict[str, Any]], None] | None = None,
    ray_address: str | None = None,
    options: RunOptions = DEFAULT_RUN_OPTIONS,
    store_options: StoreOptions | None = None,
    budget: BudgetOptions = DEFAULT_BUDGET,
    rates: RateOptions | None = None,
    prices: PriceTable | None = None,
) -> RunSummary:
    """Play every episode of ``experiment`` not yet in ``store``.

    ``limit`` stops after that many new episodes (for smoke tests); ``on_record(spec, record)`` is called for each
    episode this run stored, once it is stored. The config is validated
    and checked against the store before any episode starts. ``ray_address``: the cluster of the Ray
    executor; ``options``: the run's operational options (:class:`RunOptions`). Episodes the executor
    lost (a worker or node that died on every try) are in :attr:`RunSummary.failed`; the rest is played.
    ``store_options``: the retry budget and lease stale time of a store given by path or URL (a
    :class:`Store` object has its own).
    """
    exp = experiment if isinstance(experiment, Experiment) else load_config(experiment)
    st = store if isinstance(store, Store) else Store(store, options=store_options)
    rates = rates if rates is not None else RateOptions.validated("llm_concurrency", {"llm_concurrency": llm_concurrency})
    prices = prices if prices is not None else PriceTable()
    llms = grid_llms(exp)
    check_prices(exp, budget, prices)  # --max-cost with a model of no price: one line, before anything
    # the executor before the store is written: a run that cannot start one (a Ray address that does not answer)
    # leaves no experiment registered at 0 % for `status --watch` to wait on. HTTP episodes in flight: twice the
    # requests each endpoint allows, so that episodes waiting for an identical request or between their requests
    # do not leave a request slot unused
    ex = (make_executor(executor, workers, 2 * rates.llm_concurrency, ray_address=ray_address,
                        retries=options.episode_retries)
          if isinstance(executor, str) else executor)
    meter: Meter | None = None
    try:
        st.register(exp)
        stored_grid_models(exp, st)  # llm:SPEC causal models: the stored ones (elicited and stored on the first run)
        if any(not llm.free for llm in llms):  # a paid API: the plan this run starts from, for the report's "planned and paid"
            _store_plan(exp, st, prices)
        finished = st.finished_keys(exp.name)
        if any(p.evolve for p in exp.planners):  # chains: their sources order every episode of the grid
            specs = expand(exp)
            todo = [s for s in specs if s.key not in finished]
            total = len(specs)
        else:  # the specs of stored episodes are not built: a resumed large grid skips them fast
            total, todo = pending(exp, finished)
            specs = todo
        del finished
        summary = RunSummary(exp.name, exp.config_hash, st.url, total, total - len(todo), 0)
        started = time.perf_counter()
        if not todo or limit == 0:
            ex.close()
            return summary
        if llms:  # the LLM requests are metered (and the budget shared) through the store, by every process
            ctx = LLMContext(st.engine.url.render_as_string(hide_password=False), exp.name, budget, prices, rates)
            specs = [replace(s, llm_context=ctx) for s in specs]
            todo = [replace(s, llm_context=ctx) for s in todo]
            meter = install_context(ctx, store=st)
            summary.spend_before = summary.spend_total = meter.paid(fresh=True)
        # it may find the database away; it stores the finished episodes (StoreOptions.flush_s)
        source = make_source(st, exp.name, specs, todo, limit=limit, config_hash=exp.config_hash)
    except BaseException:
        with deferred_signals(redeliver=False):
            ex.close()
            if meter is not None:
                uninstall_context()
        raise
    spend = _SpendLine(summary, meter, (s.planner_label for s in (todo if limit is None else todo[:limit])))
    eta = EtaEstimate((s.planner_label for s in (todo if limit is None else todo[:limit])),
                      workers=getattr(ex, "workers", None))
    console = console or Console(stderr=True)
    bar = Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("episodes"),
        TimeElapsedColumn(),
        TextColumn("ETA"),
        _EtaColumn(),
        TextColumn("{task.fields[spend]}"),
        console=console,
        disable=not progress or not console.is_terminal,
        refresh_per_second=4,
    )
    plain = _PlainProgress(console, exp.name, summary.total, summary.skipped) if progress and not console.is_terminal else None
    results: Iterator[tuple[EpisodeSpec, dict[str, Any]]] | None = None

    def cleanup() -> None:
        # each step whatever the one before did: the workers end, the leases go
        try:
            close = getattr(results, "close", None)  # the executor's generator: it cancels what is queued
            if close is not None:
                close()
        finally:
            try:
                ex.close()
            finally:
                source.close()
                summary.by_others = source.by_others
                summary.failed = [(spec.key, reason) for spec, reason in source.lost_episodes]
                summary.wall_s = time.perf_counter() - started
                if meter is not None:
                    try:
                        summary.spend_total = meter.paid(fresh=True)
                        summary.paid = summary.spend_total - summary.spend_before
                    except Exception as exc:  # the store is away: the spend of the run is not known
                        log.warning("could not read the spend of %s: %s", exp.name, exc)
                    uninstall_context()

    try:
        with bar:
            task = bar.add_task(rich_escape(exp.name), total=summary.total, completed=summary.skipped, spend=spend.text(),
                                eta_at=None)
            results = ex.run(source)
            for spec, record in results:
                if BUDGET_STOP in record:  # its next request would pass the budget: no result, and nothing more claimed
                    if summary.budget_stop is None:
                        summary.budget_stop = str(record[BUDGET_STOP])
                        source.stop()
                    continue
                # stored with others that finish about then (the store's flush_s), in one transaction that releases their
                # leases (0: at once, a Ctrl-C / SIGTERM waiting for it to end but not for a database that is away)
                source.finished(spec, record)
                summary.played += 1
                summary.prompt_tokens += int(record["prompt_tokens"])
                summary.completion_tokens += int(record["completion_tokens"])
                summary.planner_s += float(record["planner_s"])
                summary.llm_s += float(record["llm_s"])
                summary.episode_s += float(record["elapsed_s"])
                summary.by_planner[spec.planner_label] = summary.by_planner.get(spec.planner_label, 0) + 1
                spend.played(spec.planner_label, record)
                if on_record is not None:  # called once the episode is stored
                    for done_spec, done_record in source.stored():
                        on_record(done_spec, done_record)
                others = source.by_others - summary.by_others
                summary.by_others = source.by_others
                now = time.perf_counter()
                eta.played(spec.planner_label, float(record["elapsed_s"]), now - started)
                left = eta.seconds_left(now - started)
                bar.update(task, advance=1 + others, spend=spend.text(), eta_at=None if left is None else now + left)
                if plain is not None:
                    plain.update(summary.played + summary.by_others, spend.text(), left)
            source.flush(guard=one_attempt)  # the last ones, within the store's retry budget
            if on_record is not None:
                for done_spec, done_record in source.stored():
                    on_record(done_spec, done_record)
    except BaseException:
        with deferred_signals(redeliver=False):  # already stopping: a second Ctrl-C changes nothing
            cleanup()
        raise
    with deferred_signals():
        cleanup()
    return summary


def _store_plan(exp: Experiment, st: Store, prices: PriceTable) -> None:
    """Store what ``causalplan experiment plan`` says of the grid now (sending nothing); a plan that cannot be made
    is a warning, never a reason not to run."""
    from causalplan.experiments.plan import plan_experiment

    try:
        st.add_plan(exp.name, exp.config_hash, plan_experiment(exp, st, prices).to_json())
    except Exception as exc:
        log.warning("could not store the plan of %s: %s: %s", exp.name, type(exc).__name__, exc)


def _clock(seconds: float) -> str:
    return time.strftime("%H:%M:%S", time.gmtime(max(seconds, 0.0)))


class _EtaColumn(ProgressColumn):
    """The time left, counting down from the last estimate (``eta_at``: when the run should end, on
    ``time.perf_counter``'s clock), which each finished episode renews (:class:`~causalplan.experiments.eta.EtaEstimate`)."""

    def render(self, task: Any) -> Text:
        eta_at = task.fields.get("eta_at")
        if task.finished:
            return Text("0:00:00", style="progress.remaining")
        if eta_at is None:
            return Text("-:--:--", style="progress.remaining")
        left = max(eta_at - time.perf_counter(), 0.0)
        return Text(f"{int(left) // 3600}:{int(left) % 3600 // 60:02d}:{int(left) % 60:02d}", style="progress.remaining")


class _PlainProgress:
    """Progress for logs (no terminal): one line at most every ``every_s`` seconds, and at the end."""

    def __init__(self, console: Console, name: str, total: int, skipped: int, every_s: float = 15.0):
        self.console, self.name, self.total, self.skipped, self.every_s = console, name, total, skipped, every_s
        self.started = self.last = time.perf_counter()

    def update(self, played: int, spend: str, seconds_left: float | None = None) -> None:
        """``seconds_left``: the estimate of :class:`~causalplan.experiments.eta.EtaEstimate` (None: not known yet);
        ``spend``: :meth:`_SpendLine.text`."""
        now = time.perf_counter()
        done = self.skipped + played
        if now - self.last < self.every_s and done < self.total:
            return
        self.last = now
        eta_text = "?" if seconds_left is None else _clock(seconds_left)
        self.console.print(
            f"{printable(self.name)}: {done}/{self.total} episodes, "
            f"elapsed {time.strftime('%H:%M:%S', time.gmtime(now - self.started))}, "
            f"ETA {eta_text}" + (f", {spend}" if spend else ""),
            highlight=False,
            markup=False,  # the experiment's name is user text
        )


class _SpendLine:
    """What the progress line says of the LLM's cost: tokens paid and USD so far (the experiment's, every run of
    it on the store: the ledger), the projected total (:class:`~causalplan.experiments.eta.CostEstimate`), and
    the tokens the response cache served apart (a full replay pays 0 tokens, $0.00)."""

    def __init__(self, summary: RunSummary, meter: Meter | None, planned: Any):
        self.summary = summary
        self.meter = meter
        self.estimate = CostEstimate(planned)

    def played(self, label: str, record: dict[str, Any]) -> None:
        paid, cached = row_usage(record)
        self.summary.cached_tokens += cached.tokens
        self.summary.cached_calls += cached.calls
        self.estimate.played(label, paid.cost_usd)

    def text(self) -> str:
        if self.meter is None:
            return ""
        try:
            total = self.meter.paid()
        except Exception:  # the store is away: said by the store's own lines
            return "LLM spend unknown"
        self.summary.spend_total = total
        cost = "" if total.unpriced and not total.cost_usd else f", {usd(total.cost_usd)}"
        left = self.estimate.cost_left()
        projected = "" if left is None or (total.unpriced and not total.cost_usd) else f" (~{usd(total.cost_usd + left)} in all)"
        return f"LLM paid {total.tokens:,} tokens{cost}{projected}, cache {self.summary.cached_tokens:,}"
