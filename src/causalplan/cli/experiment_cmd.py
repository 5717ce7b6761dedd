"""`causalplan experiment run | list-presets` and `causalplan report`.

    causalplan experiment run quick                      # a preset, store results/quick.sqlite
    causalplan experiment run my.yaml --store postgresql://.../db --executor ray
    causalplan report results/quick.sqlite --out report/
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import typer
from rich.console import Console

experiment_app = typer.Typer(
    name="experiment",
    help="Run experiment grids (configs or presets) into a results store.",
    no_args_is_help=True,
)
console = Console(stderr=True)


def default_store(name: str) -> Path:
    return Path("results") / f"{name}.sqlite"


@experiment_app.command("run")
def run_command(
    config: str = typer.Argument(..., metavar="CONFIG|PRESET", help="A config file, or a preset name (quick, paper)."),
    store: str | None = typer.Option(
        None, "--store", help="SQLite file or SQLAlchemy URL (default: results/NAME.sqlite)."
    ),
    executor: str = typer.Option("local", "--executor", help="local (processes + threads) or ray."),
    workers: int | None = typer.Option(None, "--workers", min=1, help="Worker processes (default: the CPU count)."),
    llm_concurrency: int = typer.Option(4, "--llm-concurrency", min=1, help="HTTP LLM episodes in flight."),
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
) -> None:
    """Run every episode of CONFIG not yet in the store (a rerun resumes)."""
    from causalplan.experiments import Store, load_config, run_experiment

    if executor not in ("local", "ray"):
        raise typer.BadParameter("use 'local' or 'ray'", param_hint="--executor")
    models: list[str] | str | None = None
    if causal_model:
        models = causal_model[0] if len(causal_model) == 1 else list(causal_model)
    exp = load_config(config, skip_unavailable=skip_unavailable, data_dir=data_dir, causal_model=models)
    dropped = len(exp.config.planners) - len({p.base_label or p.label for p in exp.planners})
    if dropped:
        console.print(f"[yellow]skipping {dropped} unavailable planner(s)[/yellow]")
    target = store or str(default_store(exp.name))
    st = _open_store(Store, target)
    try:
        summary = run_experiment(
            exp, st, executor=executor, workers=workers, llm_concurrency=llm_concurrency, progress=not no_progress,
            console=console, limit=limit,
        )
    except KeyboardInterrupt:
        print(f"interrupted: {st.count(exp.name)} episodes of {exp.name} are stored; rerun to resume", file=sys.stderr)
        raise typer.Exit(130) from None
    others = f", {summary.by_others} played by another run" if summary.by_others else ""
    print(
        f"{summary.experiment} ({summary.config_hash}): {summary.played} episodes played, {summary.skipped} "
        f"already stored{others}, {summary.total} in the grid; {summary.tokens:,} LLM tokens; {summary.wall_s:.1f} s"
    )
    print(f"results: {summary.store}")
    print(f"next: causalplan report {target}")


def _open_store(store_class: Any, target: str) -> Any:
    """The results store at ``target``; a path that cannot hold one is a one-line ConfigError."""
    from causalplan.errors import ConfigError

    try:
        return store_class(target)
    except OSError as exc:  # the folder cannot be created, or the file cannot be opened
        raise ConfigError(f"--store {target}: cannot create the results store there ({exc.strerror or exc})") from None


@experiment_app.command("list-presets")
def list_presets_command() -> None:
    """The experiment presets shipped with causalplan."""
    from causalplan.experiments import list_presets, preset_path

    for name, description in list_presets().items():
        print(f"{name:8s} {description}  ({preset_path(name)})")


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
    result = build_report(store, target, experiment=experiment, max_log_episodes=max_log_episodes)
    for path in result.files:
        print(path)
    print(f"open {result.html}")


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
