"""`causalplan elicit`: ask an LLM for an object's causal model and score it against the expert model."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import typer

from causalplan.cli.application import app
from causalplan.cli.option_args import backend_flag_options
from causalplan.errors import plural
from causalplan.limits import MAX_INT
from causalplan.llm.backends.base import DEFAULT_TEMPERATURE
from causalplan.llm.backends.registry import spec_files
from causalplan.llm.elicit import (
    EdgeMetrics,
    Elicitation,
    check_outputs,
    elicit_with_spec,
    elicitation_paths,
    write_elicitation,
)
from causalplan.objects import ObjectModel, Task, load_object
from causalplan.objects.basu2025 import format_line


def _row(label: str, status: str, hallucinated: int | str, m: EdgeMetrics, line: str, width: int) -> str:
    return (
        f"{label:<{width}} {status:<12} {hallucinated!s:>5} {m.model_size:>4} {m.precision:>9.3f} {m.recall:>6.3f} "
        f"{m.f1:>6.3f} {m.jaccard:>7.3f}  {line or '(empty)'}"
    )


def print_elicitation(e: Elicitation, obj: ObjectModel) -> None:
    typer.echo(
        f"{e.object} {e.task}: {plural(len(e.models), 'sample')} from {e.llm}, seed {e.seed}; "
        f"against the expert model ({len(e.reference)} attributes)"
    )
    width = max(len(m.name) for m in (*e.models, *([e.aggregate] if e.aggregate else []))) + 1
    head = f"{'model':<{width}} {'status':<12} {'hall.':>5} {'size':>4} {'precision':>9} {'recall':>6} {'F1':>6} {'Jaccard':>7}"
    typer.echo(head + "  line")
    for model, parsed, metrics in zip(e.models, e.parsed, e.metrics, strict=True):
        typer.echo(_row(model.name, str(parsed.status), len(parsed.hallucinated), metrics, format_line(model, obj), width))
    if e.aggregate is not None and e.aggregate_metrics is not None:
        typer.echo(_row(e.aggregate.name, "aggregate", "", e.aggregate_metrics, format_line(e.aggregate, obj), width))
    if e.hallucinated:
        names = sorted({n for p in e.parsed for n in p.hallucinated})
        typer.echo(f"hallucinated parts (dropped): {e.hallucinated} — {', '.join(names)}")


@app.command("elicit", context_settings={"allow_extra_args": True, "ignore_unknown_options": True},
             epilog="The flags an LLM backend declares are taken too (openai: --base-url URL, --reasoning-effort LEVEL).")
def elicit_command(
    ctx: typer.Context,
    obj_name: str = typer.Option(..., "--object", help="Catalogue name or object file."),
    task: Task = typer.Option(..., "--task", case_sensitive=False, help="assembly or troubleshooting."),
    llm: str = typer.Option("smollm2", "--llm", help="LLM backend: smollm2, PATH.gguf, openai:MODEL, scripted:FILE."),
    samples: int = typer.Option(1, "--samples", min=1, help="Samples K; with K > 1 also the aggregate model."),
    out: Path | None = typer.Option(None, "--out", help="Write the models here (authors' line format, one per sample)."),
    seed: int = typer.Option(
        0, "--seed", min=0, max=MAX_INT, help="Seed of the samples (the same seed replays the response cache)."
    ),
    temperature: float | None = typer.Option(DEFAULT_TEMPERATURE, "--temperature", help="Sampling temperature."),
    constrained: bool | None = typer.Option(
        None, "--constrained/--free", help="Schema-constrained answers (default: the backend's default)."
    ),
    no_cache: bool = typer.Option(False, "--no-cache", help="Bypass the LLM response cache."),
    force: bool = typer.Option(False, "--force", help="Replace --out files that exist (refused without it)."),
) -> None:
    """Ask an LLM for the causal model of an object; print edge precision, recall, F1 and Jaccard against the expert's.

    --out FILE gets one line per sample (an empty model is a blank line), FILE's
    ``<stem>.aggregate<suffix>`` the aggregate (edges named by at least half of the samples; K > 1),
    and ``<stem>.elicit.json`` the prompt, raw answers and metrics. A file that exists is
    refused before the LLM is asked (--force replaces it; never the object or answers file read);
    each is written atomically.
    """
    backend_flags = backend_flag_options(ctx.args)  # --base-url… : flags the LLM backends declare
    obj = load_object(obj_name)
    if out is not None:
        inputs: list[str | Path] = [Path(obj_name), *spec_files(llm).values()]
        check_outputs(elicitation_paths(out, samples), overwrite=force, inputs=inputs)
    options: dict[str, Any] = {"temperature": temperature, "constrained": constrained, **backend_flags}
    e = elicit_with_spec(obj, task, llm, samples, seed, cache=False if no_cache else None, **options)
    print_elicitation(e, obj)
    if out is not None:
        for path in write_elicitation(out, e, obj, overwrite=force):
            typer.echo(f"wrote {path}")
