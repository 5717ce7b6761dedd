"""The typer application, with one-line errors (exit status 2) for bad input."""

from __future__ import annotations

import sys
from typing import Any

import typer

from causalplan.errors import CausalplanError


class CausalplanApp(typer.Typer):
    """A Typer app that turns :class:`CausalplanError` into a one-line message and exit status 2."""

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        try:
            return super().__call__(*args, **kwargs)
        except CausalplanError as exc:
            print(f"error: {exc}", file=sys.stderr)
            sys.exit(2)


app = CausalplanApp(
    name="causalplan",
    help="Plan object assembly and troubleshooting with LLMs, human causal models and POMCP.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)
