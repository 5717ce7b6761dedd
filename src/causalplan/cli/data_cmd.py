"""`causalplan data list | get NAME | path NAME`: the data sets causalplan fetches (the authors' causal models)."""

from __future__ import annotations

import sys

import typer

from causalplan.cli.application import CausalplanGroup, fail

data_app = typer.Typer(
    name="data", help="Data sets causalplan fetches: the causal models Basu et al. (2025) published.",
    no_args_is_help=True, add_completion=False, pretty_exceptions_enable=False, rich_markup_mode=None, cls=CausalplanGroup,
)


def _size(n: int) -> str:
    return f"{n / 1024:.0f} KiB" if n < 1024 * 1024 else f"{n / 1024 / 1024:.1f} MiB"


@data_app.command("list")
def list_command() -> None:
    """Each data set: what it is, its files and size, and whether (and where) it is on this machine."""
    from causalplan.objects.datasets import DATASETS, fetched_dir, is_fetched

    for name, ds in DATASETS.items():
        where = f"fetched: {fetched_dir(name)}" if is_fetched(name) else f"not fetched (causalplan data get {name})"
        typer.echo(f"{name} — {ds.description}")
        typer.echo(f"  {len(ds.files)} files, {_size(ds.size)}, from {', '.join('github.com/' + r for r in ds.repositories)}")
        typer.echo(f"  {where}; a folder of your own: ${ds.env}")


@data_app.command("get")
def get_command(
    name: str = typer.Argument(..., metavar="NAME", help="The data set (causalplan data list)."),
    base_url: str = typer.Option(
        None, "--base-url", metavar="URL",
        help="Fetch from a mirror laid out as URL/REPOSITORY/COMMIT/PATH (default https://raw.githubusercontent.com).",
    ),
    force: bool = typer.Option(False, "--force", help="Fetch again even if the data set is there and intact."),
) -> None:
    """Fetch a data set into the user data folder ($CAUSALPLAN_DATA_DIR), every file checked by its SHA-256."""
    from rich.console import Console
    from rich.progress import BarColumn, DownloadColumn, Progress, TextColumn

    from causalplan.objects.datasets import dataset, fetch, fetched_dir, is_fetched, verify

    ds = dataset(name)
    if not force and is_fetched(name) and not verify(name):
        typer.echo(f"{name}: already here, every file intact: {fetched_dir(name)}")
        return
    columns = (TextColumn("{task.description}"), BarColumn(), DownloadColumn(), TextColumn("{task.fields[file]}"))
    with Progress(*columns, transient=True, disable=not sys.stderr.isatty(), console=Console(stderr=True)) as bar:
        task = bar.add_task(f"fetching {name}", total=ds.size, file="")
        folder = fetch(name, base_url=base_url, force=force,
                       progress=lambda f: bar.update(task, advance=f.bytes, file=f.file))
    typer.echo(f"{name}: {len(ds.files)} files ({_size(ds.size)}), every SHA-256 checked, in {folder}")


@data_app.command("path")
def path_command(name: str = typer.Argument(..., metavar="NAME", help="The data set (causalplan data list).")) -> None:
    """The folder the commands read a data set from (exit status 1, and where to get it, when there is none)."""
    from causalplan.errors import ConfigError
    from causalplan.objects.basu2025 import data_dir
    from causalplan.objects.datasets import dataset

    ds = dataset(name)
    try:
        typer.echo(str(data_dir()))
    except ConfigError:
        fail(f"{ds.name} is not on this machine: causalplan data get {ds.name} (or set ${ds.env} to a folder of its files)", 1)


def register(app: typer.Typer) -> None:
    app.add_typer(data_app, name="data")
