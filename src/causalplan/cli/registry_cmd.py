"""`causalplan planners` and `causalplan backends`: what is installed, with its declared options."""

from __future__ import annotations

import typer

from causalplan.cli.application import app


@app.command("planners")
def planners_command(
    names: list[str] = typer.Argument(None, metavar="[PLANNER]...", help="Only these planners."),
) -> None:
    """The planners (built in and installed plugins) with their options, types and defaults."""
    from causalplan.planners.registry import REGISTRY, planner_info, text_listing

    for name in names or []:
        planner_info(name)  # an unknown name is a one-line error
    typer.echo(text_listing(names or None), nl=False)
    for line in REGISTRY.problems():  # installed plugins that are not used, one line each
        typer.echo(f"warning: {line}", err=True)


@app.command("backends")
def backends_command(
    names: list[str] = typer.Argument(None, metavar="[BACKEND]...", help="Only these backends."),
) -> None:
    """The LLM backends (`--llm SPEC`) with the spec forms they take and their options."""
    from causalplan.llm.backends.registry import BACKENDS, text_listing

    typer.echo(text_listing(names or None), nl=False)
    for line in BACKENDS.problems():  # installed plugins that are not used, one line each
        typer.echo(f"warning: {line}", err=True)
