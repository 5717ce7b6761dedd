"""The typer application, with one-line errors (exit status 2) for bad input.

The error boundary is the command group's ``main``, so it holds for ``causalplan ...``,
``python -m causalplan ...`` and typer's ``CliRunner`` alike: a :class:`CausalplanError` and a
usage error (a bad option value, a missing argument) print one line, ``error: ...``, on stderr
and exit with status 2; no traceback, no box.
"""

from __future__ import annotations

import ast
import re
import sys
from typing import Any

import typer
from typer._click import exceptions as click_exceptions  # typer >= 0.20 vendors click as typer._click
from typer.core import TyperGroup

from causalplan.cli.working import wipe_early
from causalplan.errors import CausalplanError, did_you_mean, one_line
from causalplan.redact import redact
from causalplan.untrusted import printable


def fail(message: object, status: int = 2) -> None:
    """Print ``error: message`` on one line to stderr and exit with ``status`` (on a line of its own: a
    working line the entry point drew is wiped first). The message may quote a server or a file: secrets are
    masked and control characters shown escaped (:func:`~causalplan.untrusted.printable`)."""
    wipe_early()
    print(f"error: {printable(redact(one_line(message)))}", file=sys.stderr)
    sys.exit(status)


class CausalplanGroup(TyperGroup):
    """The command group whose ``main`` turns bad input into one line on stderr and exit status 2, and
    whose ``--help`` lists each command with its whole summary (the first sentence of its help, wrapped),
    not cut at the terminal's width with "..." as click does."""

    def format_commands(self, ctx: Any, formatter: Any) -> None:
        rows = []
        for name in self.list_commands(ctx):
            cmd = self.get_command(ctx, name)
            if cmd is not None and not cmd.hidden:
                rows.append((name, summary_line(cmd.short_help or cmd.help or "")))
        if rows:
            with formatter.section("Commands"):
                formatter.write_dl(rows)

    def main(self, *args: Any, standalone_mode: bool = True, **kwargs: Any) -> Any:
        kwargs["standalone_mode"] = False
        if not standalone_mode:
            return super().main(*args, **kwargs)
        try:
            rv = super().main(*args, **kwargs)
        except click_exceptions.NoArgsIsHelpError as exc:
            exc.show()
            sys.exit(exc.exit_code)
        except click_exceptions.ClickException as exc:  # usage errors: bad option values, missing arguments
            fail(usage_message(exc.format_message()), 2)
        except typer.Abort:
            fail("aborted", 1)
        except CausalplanError as exc:
            fail(exc)
        except OSError as exc:  # a path the system refuses (name too long, permission, disk full): one line
            if exc.filename is None and exc.errno is None:
                raise
            fail(_os_error(exc))
        sys.exit(rv if isinstance(rv, int) else 0)


def summary_line(text: str) -> str:
    """A command's summary for a listing: the first paragraph of its help, up to the end of its first
    sentence (``Help a person troubleshoot or assemble a real object: suggest a step, …, store it.``)."""
    first = " ".join(text.strip().split("\n\n", 1)[0].split())
    m = re.search(r"(?<=[.!?])\s", first)
    return first[: m.start()] if m else first


#: typer's message for a value that is not one of an Enum's or Literal's choices (``--task``).
_NOT_ONE_OF = re.compile(r"(?P<value>'[^']*'|\"[^\"]*\") is not one of (?P<choices>.*?)\.?$")


def usage_message(text: str) -> str:
    """A usage error as the user reads it: without the "Value error, " typer's choice check leaves in it
    (it raises a ValueError for a value that is not one of the choices), with "did you mean …"."""
    text = text.replace("Value error, ", "")
    m = _NOT_ONE_OF.search(text)
    if m is None:
        return text
    try:
        value = ast.literal_eval(m["value"])
        choices = [ast.literal_eval(c.strip()) for c in m["choices"].split(", ")]
    except (ValueError, SyntaxError):
        return text
    return text[: m.end("value")] + did_you_mean(value, choices) + text[m.end("value") :]


def _os_error(exc: OSError) -> str:
    """``PATH: what the system said`` (a long path shortened), for an OSError no command turned into its own message."""
    name = str(exc.filename) if exc.filename is not None else ""
    if len(name) > 120:
        name = f"{name[:60]}…{name[-40:]}"
    what = exc.strerror or str(exc)
    return f"{name}: {what}" if name else what


class CausalplanApp(typer.Typer):
    """A Typer app that turns :class:`CausalplanError` into a one-line message and exit status 2; its
    command groups (``causalplan experiment``) list their commands' whole summaries too."""

    def add_typer(self, typer_instance: typer.Typer, **kwargs: Any) -> None:
        if not kwargs.get("cls"):
            kwargs["cls"] = CausalplanGroup
        super().add_typer(typer_instance, **kwargs)

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        try:
            return super().__call__(*args, **kwargs)
        except CausalplanError as exc:
            fail(exc)


app = CausalplanApp(
    name="causalplan",
    help="Plan object assembly and troubleshooting with LLMs, human causal models and POMCP.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,  # help texts are plain: a docstring naming ``[/bold]`` is not markup
    cls=CausalplanGroup,
)


def _print_version(value: bool) -> None:
    if value:
        from causalplan import __version__

        print(f"causalplan {__version__}")
        raise typer.Exit()


@app.callback()
def _main(
    version: bool = typer.Option(
        False, "--version", is_eager=True, callback=_print_version, help="Print the version and exit."
    ),
) -> None:
    """Plan object assembly and troubleshooting with LLMs, human causal models and POMCP."""
    del version  # handled by its callback
