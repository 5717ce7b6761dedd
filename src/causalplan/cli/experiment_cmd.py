"""`causalplan experiment run | list-presets` and `causalplan report`.

    causalplan experiment run quick                      # a preset, store results/quick.sqlite
    causalplan experiment run my.yaml --store postgresql://.../db --executor ray
    causalplan report results/quick.sqlite --out report/

Ctrl-C (SIGINT) or SIGTERM stops a run: the stored episodes stay, the workers end, the leases are
released, one line says how many episodes are stored, and the exit status is 130 (143 for SIGTERM).
Further signals change nothing (that takes seconds at most), unless threads of HTTP LLM episodes
are still finishing their episode as the process exits: then one ends it at once.
"""

from __future__ import annotations

import atexit
import os
import shutil
import signal
import sys
import textwrap
import threading
from pathlib import Path
from typing import Any

import typer
from rich.console import Console

from causalplan.cli.option_args import PRICE_HELP, PRICES_FILE_HELP, budget_help, budget_of
from causalplan.experiments.store.retry import StoreOptions
from causalplan.options import default_text
from causalplan.run_options import RateOptions, RunOptions

experiment_app = typer.Typer(
    name="experiment",
    help="Run experiment grids (configs or presets) into a results store.",
    no_args_is_help=True,
)
console = Console(stderr=True)
_RUN_FIELDS = RunOptions.model_fields  # the flags of the run's operational options take their defaults and help here
_RATE_FIELDS = RateOptions.model_fields


def default_store(name: str) -> Path:
    return Path("results") / f"{name}.sqlite"


def _presets_help() -> str:
    """The CONFIG argument's help, naming every shipped preset (``experiment list-presets`` describes them)."""
    from causalplan.experiments import list_presets

    return f"A config file, or a preset name: {', '.join(list_presets())} (see `causalplan experiment list-presets`)."


def _store_option_help(name: str) -> str:
    """A store option's help: its declaration's description and default (:class:`StoreOptions`)."""
    info = StoreOptions.model_fields[name]
    return f"{info.description} Default {default_text(info)}."


def _field_help(model: Any, name: str) -> str:
    """An option's help from its declaration (:mod:`causalplan.run_options`)."""
    return str(model.model_fields[name].description)


_LLM_HELP = ("The LLM of every LLM planner of the grid (smollm2, PATH.gguf, openai:MODEL, scripted:FILE; "
             "`causalplan backends`): the experiment becomes NAME@MODEL (its own rows, its own default store).")
_OPTION_HELP = "With --llm: a further option of the LLM planners (and their backend), key=value; repeatable."
_NAME_HELP = "The experiment's id in the store (default: the config's name, NAME@MODEL with --llm)."
_LLM_EPILOG = ("The flags an LLM backend declares are taken too with --llm (openai: --base-url URL, --reasoning-effort "
               "LEVEL; `causalplan backends` lists every backend's options).")


# the arguments `experiment run` and `experiment plan` share, declared once
_CONFIG_ARGUMENT = typer.Argument(..., metavar="CONFIG|PRESET", help=_presets_help())
_LLM_OPTION = typer.Option(None, "--llm", metavar="SPEC", help=_LLM_HELP)
_OPTION_OPTION = typer.Option([], "--option", "-o", metavar="KEY=VALUE", help=_OPTION_HELP)
_NAME_OPTION = typer.Option(None, "--name", help=_NAME_HELP)
_PRICE_OPTION = typer.Option([], "--price", metavar="MODEL=IN,OUT[,CACHED]", help=PRICE_HELP)
_PRICES_OPTION = typer.Option(None, "--prices", metavar="FILE", help=PRICES_FILE_HELP)


def llm_override(llm: str | None, option: list[str], extra_args: list[str]) -> Any:
    """The :class:`~causalplan.experiments.config.LLMOverride` of ``--llm SPEC [--base-url URL] [-o key=value]``
    (None without ``--llm``; ``-o`` or a backend flag without it is a one-line error)."""
    from causalplan.cli.option_args import backend_flag_options, parse_options
    from causalplan.errors import ConfigError
    from causalplan.experiments.config import LLMOverride

    options = parse_options(option)
    options.update(backend_flag_options(extra_args))
    if llm is None:
        if options:
            raise ConfigError(f"{', '.join(sorted(options))}: LLM options need --llm SPEC (the LLM they are for)")
        return None
    return LLMOverride(llm.strip(), options)


@experiment_app.command("run", context_settings={"allow_extra_args": True, "ignore_unknown_options": True},
                        epilog=_LLM_EPILOG)
def run_command(
    ctx: typer.Context,
    config: str = _CONFIG_ARGUMENT,
    llm: str | None = _LLM_OPTION,
    option: list[str] = _OPTION_OPTION,
    name: str | None = _NAME_OPTION,
    store: str | None = typer.Option(
        None, "--store", help="SQLite file or SQLAlchemy URL (default: results/NAME.sqlite)."
    ),
    executor: str = typer.Option("local", "--executor", help="local (processes + threads) or ray."),
    ray_address: str | None = typer.Option(
        None, "--ray-address", metavar="HOST:PORT",
        help="The Ray cluster to join with --executor ray (its head's GCS address, ray://HOST:PORT, or auto; default "
        "$RAY_ADDRESS, else a local Ray instance). See docs/cluster.md.",
    ),
    episode_retries: int = typer.Option(
        _RUN_FIELDS["episode_retries"].default, "--episode-retries", help=_RUN_FIELDS["episode_retries"].description
    ),
    workers: int | None = typer.Option(None, "--workers", min=1, help="Worker processes (default: the CPU count)."),
    llm_concurrency: int = typer.Option(
        _RATE_FIELDS["llm_concurrency"].default, "--llm-concurrency", min=1, help=_field_help(RateOptions, "llm_concurrency")
    ),
    rpm: float | None = typer.Option(None, "--rpm", metavar="N", help=_field_help(RateOptions, "rpm")),
    tpm: int | None = typer.Option(None, "--tpm", metavar="N", help=_field_help(RateOptions, "tpm")),
    max_cost: float | None = typer.Option(None, "--max-cost", metavar="USD", help=budget_help("max_cost")),
    max_tokens: int | None = typer.Option(None, "--max-tokens", metavar="N", help=budget_help("max_tokens")),
    max_calls: int | None = typer.Option(None, "--max-calls", metavar="N", help=budget_help("max_calls")),
    price: list[str] = _PRICE_OPTION,
    prices_file: Path | None = _PRICES_OPTION,
    skip_unavailable: bool = typer.Option(
        False, "--skip-unavailable", help="Drop planners whose module is not installed instead of failing."
    ),
    no_progress: bool = typer.Option(False, "--no-progress", help="No progress bar."),
    limit: int | None = typer.Option(None, "--limit", min=0, help="Stop after this many new episodes (a rerun goes on)."),
    causal_model: list[str] | None = typer.Option(
        None, "--causal-model", metavar="SPEC",
        help="Replace the config's causal_model (repeat for a list): expert, none, crowd, crowd:N, crowd#K, aggregate, "
        "ensemble, chatgpt, llm:SPEC, FILE, FILE:LINE. Changes the config hash: use another --store or name.",
    ),
    data_dir: Path | None = typer.Option(
        None, "--data-dir",
        help="Folder of Basu et al.'s causal-model files (default $CAUSALPLAN_BASU2025_DIR, else ../shared/basu2025).",
    ),
    db_retry_s: float | None = typer.Option(None, "--db-retry-s", metavar="SECONDS", help=_store_option_help("retry_s")),
    lease_stale_s: float | None = typer.Option(
        None, "--lease-stale-s", metavar="SECONDS", help=_store_option_help("lease_stale_s")
    ),
    db_flush_s: float | None = typer.Option(
        None, "--db-flush-s", metavar="SECONDS", help=_store_option_help("flush_s")
    ),
) -> None:
    """Run every episode of CONFIG not yet in the store (a rerun resumes)."""
    from causalplan.errors import plural
    from causalplan.experiments import Store, load_config, run_experiment
    from causalplan.redact import redact, redact_password
    from causalplan.untrusted import printable

    if executor not in ("local", "ray"):
        raise typer.BadParameter("use 'local' or 'ray'", param_hint="--executor")
    run_options = RunOptions.validated("--episode-retries", {"episode_retries": episode_retries})
    if ray_address is not None and executor != "ray":
        from causalplan.errors import ConfigError

        raise ConfigError(f"--ray-address {ray_address}: only with --executor ray")
    models: list[str] | str | None = None
    if causal_model:
        models = causal_model[0] if len(causal_model) == 1 else list(causal_model)
    values: dict[str, float] = {}
    for key, flag, value in (("retry_s", "--db-retry-s", db_retry_s), ("lease_stale_s", "--lease-stale-s", lease_stale_s),
                             ("flush_s", "--db-flush-s", db_flush_s)):
        if value is not None:  # checked by the declaration: one line naming the flag
            values[key] = getattr(StoreOptions.validated(flag, {key: value}), key)
    store_options = StoreOptions(**values)
    from causalplan.llm.pricing import price_table

    budget = budget_of(max_cost, max_tokens, max_calls)
    rates = RateOptions.validated("rate limits", {"llm_concurrency": llm_concurrency, "rpm": rpm, "tpm": tpm})
    prices = price_table(price, prices_file)
    exp = load_config(config, skip_unavailable=skip_unavailable, data_dir=data_dir, causal_model=models,
                      llm=llm_override(llm, option, ctx.args), name=name)
    dropped = len(exp.config.planners) - len({p.base_label or p.label for p in exp.planners})
    if dropped:
        console.print(f"[yellow]skipping {plural(dropped, 'unavailable planner')}[/yellow]")
    target = store or str(default_store(exp.name))
    _refuse_memory_store(target)
    st = _open_store(Store, target, store_options)
    stop = _Stop()
    stop.install()
    try:
        summary = run_experiment(
            exp, st, executor=executor, workers=workers, llm_concurrency=llm_concurrency, progress=not no_progress,
            console=console, limit=limit, ray_address=ray_address, options=run_options, budget=budget, rates=rates,
            prices=prices,
        )
    except BaseException as exc:
        # a signal wins over what it caused on the way (a worker that died of the group's SIGTERM, say)
        if not isinstance(exc, KeyboardInterrupt) and stop.signum is None:
            stop.uninstall()
            raise
        signum = stop.signum or signal.SIGINT
        what = "terminated" if signum == signal.SIGTERM else "interrupted"
        stored = st.count(exp.name)
        print(f"{what}: {plural(stored, 'episode')} of {exp.name} {'is' if stored == 1 else 'are'} stored; rerun to resume",
              file=sys.stderr)
        stop.stopped(128 + signum)
        raise typer.Exit(128 + signum) from None
    stop.uninstall()
    others = f", {summary.by_others} played by another run" if summary.by_others else ""
    print(
        f"{summary.experiment} ({summary.config_hash}): {plural(summary.played, 'episode')} played, {summary.skipped} "
        f"already stored{others}, {summary.total} in the grid; {spend_text(summary)}{summary.wall_s:.1f} s"
    )
    print(f"results: {redact_password(summary.store)}")  # a store URL's password is never printed
    if summary.budget_stop is not None:
        from causalplan.errors import BUDGET_EXIT_STATUS

        left = summary.total - st.count(exp.name)
        print(f"stopped: {summary.budget_stop}; {plural(left, 'episode')} of {exp.name} left: rerun with a larger "
              "budget to resume (nothing already answered is asked again)", file=sys.stderr)
        raise typer.Exit(BUDGET_EXIT_STATUS)
    if summary.failed:
        for key, reason in summary.failed:
            print(f"failed: {key}: {printable(redact(reason))}", file=sys.stderr)  # a worker's or server's words
        print(f"error: {len(summary.failed)} episodes of {exp.name} failed (the rest of the grid is stored); "
              "rerun the same command to play them", file=sys.stderr)
        raise typer.Exit(1)
    print(f"next: causalplan report {redact_password(target) if '://' in target else target}")


def spend_text(summary: Any) -> str:
    """The end-of-run line's LLM part: what this run paid (tokens, calls, USD) apart from what the response cache
    served, and the experiment's total on the store; "" for a run without LLM requests."""
    from causalplan.errors import plural
    from causalplan.llm.pricing import usd

    paid, total = summary.paid, summary.spend_total
    if not (paid.calls or summary.cached_calls or total.calls):
        return ""
    cost = "" if paid.unpriced and not paid.cost_usd else f", {usd(paid.cost_usd)}"
    all_cost = "" if total.unpriced and not total.cost_usd else f", {usd(total.cost_usd)}"
    estimated = f" ({plural(paid.estimated, 'call')} counted: no usage from the server)" if paid.estimated else ""
    return (f"LLM: paid {paid.tokens:,} tokens in {plural(paid.calls, 'call')}{cost}{estimated}, the cache served "
            f"{summary.cached_tokens:,} tokens in {plural(summary.cached_calls, 'call')}; the experiment paid "
            f"{total.tokens:,} tokens{all_cost} in all; ")


class _Stop:
    """SIGINT and SIGTERM during a run: the first raises KeyboardInterrupt (the runner stops, releasing
    everything); later ones do nothing while that is under way, nor after it (:meth:`stopped`), except
    end the process at once if threads still running an LLM episode hold its exit."""

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self) -> None:
        self.signum: int | None = None
        self.exit_code: int | None = None
        self.previous: dict[int, Any] = {}

    def install(self) -> None:
        for signum in self.SIGNALS:
            handler = signal.getsignal(signum)
            if handler in (signal.SIG_IGN, None):  # ignored by whoever started us (nohup, a background job): stays so
                continue
            try:
                signal.signal(signum, self)
            except ValueError:  # not the main thread: the signals keep their handlers
                return
            self.previous[signum] = handler

    def uninstall(self) -> None:
        for signum, handler in self.previous.items():
            signal.signal(signum, handler)
        self.previous.clear()

    def stopped(self, exit_code: int) -> None:
        """The run is stopped, its store safe, and the process about to exit with ``exit_code``."""
        others = [t for t in threading.enumerate() if t is not threading.main_thread() and not t.daemon and t.is_alive()]
        if others:  # threads of LLM episodes (they cannot be stopped): the exit waits for them, a signal ends it
            self.exit_code = exit_code
            atexit.register(self.ignore)  # the threads are done: nothing left to interrupt
        else:
            self.ignore()

    def ignore(self) -> None:
        """Ignore the signals from now on: ignored, they stay so to the end of the interpreter's exit (handled
        or left to their default action, one would end the process by the signal instead of its exit status)."""
        for signum in self.previous:
            signal.signal(signum, signal.SIG_IGN)

    def __call__(self, signum: int, frame: Any) -> None:
        if self.signum is None:
            self.signum = signum
            raise KeyboardInterrupt
        if self.exit_code is not None:
            sys.stderr.flush()
            sys.stdout.flush()
            os._exit(self.exit_code)


def _refuse_memory_store(target: str) -> None:
    """An in-memory SQLite store (``sqlite://``, ``sqlite:///:memory:``, ``?mode=memory``) is lost when the
    run ends: a one-line :class:`~causalplan.errors.ConfigError` before anything is played."""
    from sqlalchemy.engine import make_url
    from sqlalchemy.exc import ArgumentError

    from causalplan.errors import ConfigError

    if "://" not in target:  # a path (even ":memory:") is a file
        return
    try:
        url = make_url(target)
    except (ArgumentError, ValueError):
        return  # the store reports a bad URL itself
    memory = url.database in (None, "", ":memory:") or str(url.query.get("mode", "")) == "memory" or (
        (url.database or "").startswith("file::memory:"))
    if url.get_backend_name() == "sqlite" and memory:
        raise ConfigError(f"--store {target[:80]}: an in-memory store is lost when the run ends; give a file or a database URL")


def _open_store(store_class: Any, target: str, options: StoreOptions | None = None) -> Any:
    """The results store at ``target``; a path that cannot hold one is a one-line ConfigError."""
    from causalplan.errors import ConfigError

    try:
        return store_class(target, options=options)
    except OSError as exc:  # the folder cannot be created, or the file cannot be opened
        raise ConfigError(f"--store {target}: cannot create the results store there ({exc.strerror or exc})") from None


@experiment_app.command("plan", context_settings={"allow_extra_args": True, "ignore_unknown_options": True},
                        epilog=_LLM_EPILOG)
def plan_command(
    ctx: typer.Context,
    config: str = _CONFIG_ARGUMENT,
    llm: str | None = _LLM_OPTION,
    option: list[str] = _OPTION_OPTION,
    name: str | None = _NAME_OPTION,
    store: str | None = typer.Option(
        None, "--store", help="The results store whose episodes are already played (default: results/NAME.sqlite, if it "
        "exists; none is made)."
    ),
    price: list[str] = _PRICE_OPTION,
    prices_file: Path | None = _PRICES_OPTION,
    as_json: bool = typer.Option(False, "--json", help="Print the plan as one JSON object."),
) -> None:
    """What CONFIG's LLM planners will ask and may cost, before anything runs: episodes, calls (expected and at most),
    prompt and completion tokens, the requests the response cache already answers, USD per model. Sends nothing."""
    from causalplan.experiments import load_config
    from causalplan.experiments.plan import plan_experiment, plan_json_text
    from causalplan.llm.pricing import price_table

    prices = price_table(price, prices_file)  # a bad price: one line, before anything is loaded
    exp = load_config(config, llm=llm_override(llm, option, ctx.args), name=name)
    target = store or str(default_store(exp.name))
    plan = plan_experiment(exp, target, prices)
    print(plan_json_text(plan) if as_json else plan.text())


@experiment_app.command("list-presets")
def list_presets_command() -> None:
    """The experiment presets shipped with causalplan."""
    from causalplan.experiments import list_presets, preset_path

    width = max(40, min(shutil.get_terminal_size().columns, 100))
    for name, description in list_presets().items():
        print(name)
        print(textwrap.fill(description, width, initial_indent="    ", subsequent_indent="    ",
                            break_long_words=False, break_on_hyphens=False))
        print(f"    {preset_path(name)}")


def report_command(
    store: str = typer.Argument(..., metavar="STORE", help="The results store (SQLite file or SQLAlchemy URL)."),
    out: Path | None = typer.Option(None, "--out", help="Output folder (default: STORE's name + -report, beside it)."),
    experiment: str | None = typer.Option(None, "--experiment", help="Which experiment of the store."),
    max_log_episodes: int = typer.Option(
        400, "--max-log-episodes", min=0, help="Episodes whose decision log the HTML page shows in full."
    ),
) -> None:
    """Tables, figures, the headline comparison and an HTML page, from the store only."""
    from causalplan.report import build_report

    target = out or _default_report_dir(store)
    result = build_report(store, target, experiment=experiment, max_log_episodes=max_log_episodes,
                          sessions=assist_sessions)
    for path in result.files:
        print(path)
    print(f"open {result.html}")


def assist_sessions(st: Any) -> list[dict[str, Any]]:
    """The assistant's sessions of a results store as episode rows, for the report (which does not import the assistant)."""
    from causalplan.assist.session import session_rows
    from causalplan.assist.store import AssistStore

    return session_rows(AssistStore(st))


def _default_report_dir(store: str) -> Path:
    if "://" in store:
        return Path("report")
    p = Path(store)
    return p.with_name(p.stem + "-report")


def register(app: Any) -> None:
    """Add ``experiment`` and ``report`` to the causalplan app."""
    app.add_typer(experiment_app, name="experiment")
    app.command("report")(report_command)


def main(argv: list[str] | None = None) -> None:
    """Run these commands alone (``python -m causalplan.cli.experiment_cmd experiment run ...``)."""
    from causalplan.errors import CausalplanError

    app = typer.Typer(no_args_is_help=True, add_completion=False, pretty_exceptions_enable=False)
    register(app)
    try:
        app(argv)
    except CausalplanError as exc:
        print(f"error: {exc}", file=sys.stderr)
        sys.exit(2)


if __name__ == "__main__":
    main()
