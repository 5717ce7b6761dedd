"""`causalplan plugins check NAME`: the plugin checker (:func:`causalplan.planners.check.check_plugin`)."""

from __future__ import annotations

import typing

import typer

from causalplan.cli.application import CausalplanGroup
from causalplan.limits import MAX_INT

plugins_app = typer.Typer(
    name="plugins", help="Check a planner or LLM-backend plugin, as its author would before publishing it.",
    no_args_is_help=True, add_completion=False, pretty_exceptions_enable=False, rich_markup_mode=None, cls=CausalplanGroup,
)


@plugins_app.command("check")
def check_command(
    name: str = typer.Argument(..., metavar="NAME", help="The planner or LLM backend (a qualified DIST:NAME too)."),
    llm: str | None = typer.Option(None, "--llm", help="The spec to play a backend with (table:answers.csv), or an "
                                                      "LLM planner's backend."),
    option: list[str] = typer.Option([], "--option", "-o", help="An option to play with, key=value; repeatable."),
    obj: str = typer.Option("wall_lamp", "--object", help="The object whose problems are played (catalogue name or file)."),
    seed: int = typer.Option(0, "--seed", min=0, max=MAX_INT, help="The seed both plays use."),
    kind: str | None = typer.Option(None, "--kind", help="planner or backend, when both are so named."),
) -> None:
    """Play the plugin twice with one seed (the second time in a fresh interpreter) and compare; check its actions,
    that its settings and records are JSON, that bad options are refused and, for an LLM backend, that its declared
    options reach the response cache's key. One line per check; exit status 1 when one fails."""
    from causalplan.cli.option_args import parse_options
    from causalplan.errors import ConfigError
    from causalplan.planners.check import Kind, check_plugin

    if kind not in (None, "planner", "backend"):
        raise ConfigError(f"--kind {kind!r}: must be planner or backend")
    report = check_plugin(name, llm=llm, options=parse_options(option), object_ref=obj, seed=seed,
                          kind=typing.cast(Kind | None, kind))
    typer.echo(report.text())
    if not report.ok:
        raise typer.Exit(1)


def register(app: typer.Typer) -> None:
    app.add_typer(plugins_app, name="plugins")
