"""`causalplan status STORE [--experiment NAME] [--watch [--interval S] [--count N]]`: where a grid stands.

Per experiment: episodes stored of the grid's total, the runs holding leases per host (episodes, heartbeat
age, stale or not), episodes stored per minute over the last minutes with an ETA, and the episodes that
failed and are still not stored, with their errors (:mod:`causalplan.experiments.progress`). It reads the
store only: run it from any machine that can reach it, while runs play the grid.

``--watch`` prints it again every ``--interval`` seconds until every grid is complete and no lease is held,
or ``--count`` times; Ctrl-C ends it (exit status 130, nothing printed). With ``--experiment NAME`` it waits,
saying so once, for an experiment its runs have not registered yet (they may still be starting).

A run whose process is gone (it ran on this host identity: :func:`causalplan.processes.host_id`) is shown so,
not with its last heartbeat as if it played on; with no live run holding a lease, no rate or ETA is shown.
"""

from __future__ import annotations

import sys
import time
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import typer

from causalplan.cli.application import app


@app.command("status")
def status_command(
    store: str = typer.Argument(..., metavar="STORE", help="The results store (SQLite file or SQLAlchemy URL)."),
    experiment: str | None = typer.Option(None, "--experiment", help="Only this experiment of the store."),
    watch: bool = typer.Option(False, "--watch", help="Refresh until the grids are complete (Ctrl-C ends it)."),
    interval: float = typer.Option(5.0, "--interval", min=0.5, max=3600, help="Seconds between refreshes with --watch."),
    count: int | None = typer.Option(None, "--count", min=1, help="With --watch: stop after this many refreshes."),
) -> None:
    """Episodes stored of each grid, who holds leases (heartbeat ages), the rate, an ETA and failed episodes."""
    st = _open(store)
    try:
        if not watch:
            typer.echo(status_text(st, experiment), nl=False)
            return
        _watch(st, experiment, interval, count)
    finally:
        st.close()


def _open(store: str) -> Any:
    from causalplan.errors import ConfigError
    from causalplan.experiments import Store

    if "://" not in store and not Path(store).is_file():
        raise ConfigError(f"{store}: no such results store" + (" (it is a folder)" if Path(store).is_dir() else ""))
    from causalplan.experiments.store import NewerStoreError

    st = Store(store, migrate=False)
    try:
        st.check_version()  # a store a newer causalplan wrote: one line, nothing read
        st.experiments()
    except NewerStoreError:
        st.close()
        raise
    except Exception as exc:  # not a store, a damaged file, a server that does not answer
        st.close()
        from causalplan.errors import one_line
        from causalplan.redact import redact

        reason = getattr(exc, "orig", None) or exc
        raise ConfigError(f"{redact(store)}: not a readable causalplan results store ({one_line(reason)[:200]})") from None
    return st


def _watch(st: Any, experiment: str | None, interval: float, count: int | None) -> None:
    from causalplan.experiments.progress import store_status
    from causalplan.untrusted import printable

    shown = 0
    said_waiting = False
    try:
        while True:
            statuses = store_status(st, experiment)
            if experiment is not None and not statuses:  # its runs are still starting: wait for it, said once
                if not said_waiting:
                    typer.echo(f"waiting for experiment {printable(experiment)!s} to appear in the store {st.url} "
                               "(its runs may still be starting; Ctrl-C ends the watch)")
                    said_waiting = True
                shown += 1
                if count is not None and shown >= count:
                    return
                time.sleep(interval)
                continue
            text = status_text(st, experiment, statuses)
            if sys.stdout.isatty():
                text = "\x1b[H\x1b[2J" + text  # redraw in place
            typer.echo(text, nl=False)
            shown += 1
            done = all(s.complete and not s.holders for s in statuses)
            if done or (count is not None and shown >= count):
                return
            time.sleep(interval)
    except KeyboardInterrupt:
        raise typer.Exit(130) from None


def status_text(st: Any, experiment: str | None = None, statuses: list[Any] | None = None) -> str:
    """The status of the store's experiments as lines of text."""
    from causalplan.errors import ConfigError, plural
    from causalplan.experiments.progress import grid_line, store_status
    from causalplan.processes import host_name
    from causalplan.redact import redact
    from causalplan.untrusted import printable

    statuses = store_status(st, experiment) if statuses is None else statuses
    now = datetime.now(UTC)
    lines = [f"store {redact(st.url)} at {now:%Y-%m-%d %H:%M:%S} UTC"]
    if not statuses:
        if experiment is not None:
            names = ", ".join(e.id for e in st.experiments()) or "none"
            raise ConfigError(f"the store {redact(st.url)} has no experiment {experiment!r} ({names})")
        lines.append("no experiment yet")
    for s in statuses:
        pct = f" ({100 * s.stored / s.total:.0f} %)" if s.total else ""
        lines.append(f"experiment {s.id} (config {s.config_hash}): {grid_line(s.stored, s.total)}{pct}")
        lines.append("  rate: " + _rate_text(s, now))
        if s.spend is not None and s.spend.calls:
            lines.append("  LLM: " + _spend_text(s))
        n_leases = sum(h.episodes for h in s.holders)
        lines.append(f"  leases: {n_leases} held by {plural(len(s.holders), 'run')}"
                     + (":" if s.holders else ""))
        shown_hosts = _host_names(s.hosts)
        for host, holders in s.hosts.items():
            lines.append(f"    {shown_hosts[host]}")
            for h in holders:
                if h.gone:
                    state = " (its process is gone: its episodes go to another run)"
                else:
                    state = " (stale: its episodes go to another run)" if h.stale else ""
                lines.append(f"      pid {h.pid}: {plural(h.episodes, 'episode')}, "
                             f"heartbeat {_age(h.heartbeat_age_s)} ago{state}")
        if s.failures:
            lines.append(f"  failed: {plural(len(s.failures), 'episode')} not stored "
                         "(a rerun plays them):")
            for f in s.failures:
                lines.append(f"    {f.key}: {redact(f.error)} ({host_name(f.host)}, {f.failed_at[:19].replace('T', ' ')} UTC)")
    # what the store holds was written by any run (a host name, a worker's or a server's error): shown escaped
    return "\n".join(printable(line) for line in lines) + "\n"


def _host_names(hosts: dict[str, Any]) -> dict[str, str]:
    """How each lease host is shown: its host name, with its identity's digest where two hosts share the name
    (machines cloned from one image, containers of one name: :func:`causalplan.processes.host_id`)."""
    from collections import Counter

    from causalplan.processes import HOST_ID_SEP, host_name

    count = Counter(host_name(h) for h in hosts)
    return {h: h.replace(HOST_ID_SEP, " #", 1) if count[host_name(h)] > 1 else host_name(h) for h in hosts}


def _spend_text(s: Any) -> str:
    """``paid 12,345 tokens in 40 calls, $0.42 (projected $3.10 for the grid)``: the experiment's requests, every run."""
    from causalplan.errors import plural
    from causalplan.llm.pricing import usd

    p = s.spend
    cost = f", {usd(p.cost_usd)}" if not p.unpriced or p.cost_usd else ""
    unpriced = f" ({plural(p.unpriced, 'call')} of a model without a price)" if p.unpriced else ""
    estimated = f" ({plural(p.estimated, 'call')} counted: the server gave no usage)" if p.estimated else ""
    projected = "" if s.projected_usd is None else f" (projected {usd(s.projected_usd)} for the grid)"
    return f"paid {p.tokens:,} tokens in {plural(p.calls, 'call')}{cost}{projected}{unpriced}{estimated}"


def _rate_text(s: Any, now: datetime) -> str:
    minutes = " ".join(str(n) for n in s.per_minute)
    if not s.complete and not s.playing:  # a rate then foresees nothing: no run is there to keep it
        stored = "no episode stored yet" if s.rate_per_min is None else f"per minute, oldest first: {minutes}"
        return f"no run is playing the grid now ({stored}); no ETA: rerun the command to resume"
    if s.rate_per_min is None:
        return "no episode stored yet"
    rate = f"{s.rate_per_min:.1f} episodes/min over the last {len(s.per_minute)} min (per minute, oldest first: {minutes})"
    if s.complete:
        return rate + "; the grid is complete"
    if s.eta_s is None:
        return rate + "; ETA unknown" + ("" if s.total is not None else " (grid size unknown)")
    end = datetime.fromtimestamp(now.timestamp() + s.eta_s, UTC)
    return rate + f"; ETA {_age(s.eta_s)} ({end:%H:%M} UTC)"


def _age(seconds: float) -> str:
    if seconds < 120:
        return f"{seconds:.0f} s"
    if seconds < 7200:
        return f"{seconds / 60:.0f} min"
    return f"{seconds / 3600:.1f} h"
