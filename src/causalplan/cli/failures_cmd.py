"""`causalplan failures STORE [--by model|object|task]`: what the LLM got wrong, counted.

The same table as the report's "What the LLM got wrong" (:mod:`causalplan.report.failures`):
the rate of each failure class with its Wilson 95 % interval, the steps to the first valid new
answer, the longest run of repeats and the tokens per useful step.
"""

from __future__ import annotations

import typer

from causalplan.cli.application import app

_BY = {"model": "model", "object": "object", "task": "task"}


@app.command("failures")
def failures_command(
    store: str = typer.Argument(..., metavar="STORE", help="The results store (SQLite file or SQLAlchemy URL)."),
    by: str | None = typer.Option(
        None, "--by", metavar="model|object|task",
        help="Group by planner × LLM, × object or × task (default: planner × LLM × object × task).",
    ),
    experiment: str | None = typer.Option(None, "--experiment", help="Which experiment of the store."),
) -> None:
    """The failure class of every LLM answer in a results store, counted per planner × LLM × object × task."""
    from causalplan.report.failures import failures_text, store_failures

    if by is not None and by not in _BY:
        raise typer.BadParameter(f"must be one of {', '.join(_BY)}, got {by!r}", param_hint="--by")
    typer.echo(failures_text(store_failures(store, experiment=experiment, by=_BY.get(by or "", "cell"))), nl=False)
