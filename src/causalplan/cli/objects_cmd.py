"""`causalplan objects`, `show` and `references`: look at the catalogue."""

from __future__ import annotations

import typer
from rich.console import Console
from rich.table import Table

from causalplan.cli.app import app
from causalplan.objects import CATALOGUE, Task, load_object
from causalplan.planners.closed_form import expected_task_reward
from causalplan.pomdp.belief import DEFAULT_ALPHA

console = Console()


@app.command("objects")
def objects_command() -> None:
    """List the objects of the catalogue."""
    table = Table("object", "parts", "pairs P", "true connections", "faults", "problem")
    for name in CATALOGUE:
        obj = load_object(name)
        table.add_row(name, str(obj.n_parts), str(obj.n_pairs), str(len(obj.connections)), str(len(obj.faults)), obj.problem)
    console.print(table)


@app.command("show")
def show_command(obj_name: str = typer.Argument(..., metavar="OBJECT", help="Catalogue name or object file.")) -> None:
    """Print an object's parts, functions, ground truth and causal models."""
    obj = load_object(obj_name)
    console.print(f"[bold]{obj.name}[/bold] ({obj.display_name}): {obj.function}")
    table = Table("part", "function", "aliases")
    for part in obj.parts:
        aliases = sorted(k for k, v in obj.aliases.items() if v == part and k != part.lower())
        table.add_row(part, obj.part_functions[part], ", ".join(aliases))
    console.print(table)
    console.print("[bold]Assembly[/bold]")
    console.print("  true connections: " + ", ".join(sorted(a.label for a in obj.connections)))
    for name, model in obj.causal_models.get(Task.ASSEMBLY, {}).items():
        console.print(f"  causal model {name}: " + ", ".join(sorted(a.label for a in model.attributes)))
    console.print("[bold]Troubleshooting[/bold]")
    console.print(f"  problem: {obj.problem}")
    console.print("  fault locations: " + ", ".join(f.label for f in obj.faults))
    for name, model in obj.causal_models.get(Task.TROUBLESHOOTING, {}).items():
        console.print(f"  causal model {name}: " + ", ".join(sorted(a.label for a in model.attributes)))


@app.command("references")
def references_command(
    alpha: float = typer.Option(DEFAULT_ALPHA, help="α of the HCM prior."),
) -> None:
    """Exact expected rewards of greedy (HCM prior) and random play, for every object and task."""
    table = Table(
        "object", "task", "max", "greedy+hcm", "%", "random", "%", "max (Basu)", "greedy (Basu)", "random (Basu)",
        title="Closed-form references (paper units, then Basu et al. 2025 units)",
    )
    for name in CATALOGUE:
        obj = load_object(name)
        for task in Task:
            g = expected_task_reward(obj, task, "hcm", alpha)
            r = expected_task_reward(obj, task, "none")
            table.add_row(
                name, str(task), f"{g.max_reward:g}", f"{g.reward:.2f}", f"{g.reward_pct:.1f}", f"{r.reward:.2f}",
                f"{r.reward_pct:.1f}", f"{g.basu_max_reward:g}", f"{g.basu_reward:.2f}", f"{r.basu_reward:.2f}",
            )
    console.print(table)
