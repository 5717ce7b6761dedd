"""Run an experiment into a store: skip what is stored, play the rest, commit as they finish.

Resuming is the same command: the episodes already in the store (same experiment id and
config hash) are skipped. Finished episodes are written by this process only (workers
return records), one transaction each, so a killed run loses at most the episodes in flight.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)

from causalplan.experiments.config import Experiment, load_config
from causalplan.experiments.executors import Executor, make_executor
from causalplan.experiments.grid import EpisodeSpec, expand
from causalplan.experiments.store import Store


@dataclass
class RunSummary:
    experiment: str
    config_hash: str
    store: str
    total: int
    skipped: int
    played: int
    prompt_tokens: int = 0
    completion_tokens: int = 0
    wall_s: float = 0.0
    planner_s: float = 0.0
    llm_s: float = 0.0
    episode_s: float = 0.0
    by_planner: dict[str, int] = field(default_factory=dict)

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
) -> RunSummary:
    """Play every episode of ``experiment`` not yet in ``store``.

    ``limit`` stops after that many new episodes (for smoke tests). The config is validated
    and checked against the store before any episode starts.
    """
    exp = experiment if isinstance(experiment, Experiment) else load_config(experiment)
    st = store if isinstance(store, Store) else Store(store)
    st.register(exp)
    specs = expand(exp)
    finished = st.finished_keys(exp.name)
    todo = [s for s in specs if s.key not in finished]
    summary = RunSummary(exp.name, exp.config_hash, st.url, len(specs), len(specs) - len(todo), 0)
    if limit is not None:
        todo = todo[:limit]
    started = time.perf_counter()
    if not todo:
        return summary
    ex = make_executor(executor, workers, llm_concurrency) if isinstance(executor, str) else executor
    console = console or Console(stderr=True)
    bar = Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("episodes"),
        TimeElapsedColumn(),
        TextColumn("ETA"),
        TimeRemainingColumn(),
        TextColumn("{task.fields[tokens]} LLM tokens"),
        console=console,
        disable=not progress or not console.is_terminal,
        refresh_per_second=4,
        speed_estimate_period=900,  # LLM episodes take minutes: estimate the rate over a long window
    )
    plain = _PlainProgress(console, exp.name, len(specs), summary.skipped) if progress and not console.is_terminal else None
    try:
        with bar:
            task = bar.add_task(exp.name, total=len(specs), completed=summary.skipped, tokens=0)
            for spec, record in ex.run(todo):
                st.add_episodes(exp.name, exp.config_hash, [record])  # one transaction per episode
                summary.played += 1
                summary.prompt_tokens += int(record["prompt_tokens"])
                summary.completion_tokens += int(record["completion_tokens"])
                summary.planner_s += float(record["planner_s"])
                summary.llm_s += float(record["llm_s"])
                summary.episode_s += float(record["elapsed_s"])
                summary.by_planner[spec.planner_label] = summary.by_planner.get(spec.planner_label, 0) + 1
                if on_record is not None:
                    on_record(spec, record)
                bar.update(task, advance=1, tokens=f"{summary.tokens:,}")
                if plain is not None:
                    plain.update(summary.played, summary.tokens)
    finally:
        ex.close()
        summary.wall_s = time.perf_counter() - started
    return summary


class _PlainProgress:
    """Progress for logs (no terminal): one line at most every ``every_s`` seconds, and at the end."""

    def __init__(self, console: Console, name: str, total: int, skipped: int, every_s: float = 15.0):
        self.console, self.name, self.total, self.skipped, self.every_s = console, name, total, skipped, every_s
        self.started = self.last = time.perf_counter()

    def update(self, played: int, tokens: int) -> None:
        now = time.perf_counter()
        done = self.skipped + played
        if now - self.last < self.every_s and done < self.total:
            return
        self.last = now
        rate = played / max(now - self.started, 1e-9)
        eta = (self.total - done) / rate if rate > 0 else float("nan")
        eta_text = time.strftime("%H:%M:%S", time.gmtime(eta)) if eta == eta else "?"
        self.console.print(
            f"{self.name}: {done}/{self.total} episodes, elapsed {time.strftime('%H:%M:%S', time.gmtime(now - self.started))}, "
            f"ETA {eta_text}, {tokens:,} LLM tokens",
            highlight=False,
        )
