"""`causalplan objects`, `show` and `references`: look at the catalogue."""

from __future__ import annotations

import typer
from rich.console import Console
from rich.table import Column, Table
from rich.text import Text

from causalplan.cli.application import app
from causalplan.objects import CATALOGUE, Task, load_object
from causalplan.planners.closed_form import references
from causalplan.pomdp.belief import DEFAULT_ALPHA

console = Console()

#: The width tables get when the output is not a terminal: wide enough that no cell is cut short.
PIPED_WIDTH = 10_000


def print_table(table: Table) -> None:
    """Print a table: fitted to the terminal, or, when piped, at its full width (rich would
    otherwise lay it out for 80 columns and cut names short with "…")."""
    if console.is_terminal:
        console.print(table)
    else:
        Console(width=PIPED_WIDTH).print(table)


#: Below this terminal width ``causalplan objects`` shows only the name, the parts and the problem.
NARROW_WIDTH = 72


@app.command("objects")
def objects_command() -> None:
    """List the objects of the catalogue (the name to type first, kept whole at any terminal width)."""
    objects = [load_object(name) for name in CATALOGUE]
    name_column = Column("object", no_wrap=True, min_width=max(len(o.name) for o in objects))
    if console.is_terminal and console.width < NARROW_WIDTH:
        table = Table(name_column, Column("parts", no_wrap=True), "problem",
                      caption="causalplan show OBJECT: its pairs, connections and faults", caption_justify="left")
        for obj in objects:
            table.add_row(obj.name, str(obj.n_parts), Text(obj.problem))
    else:
        table = Table(name_column, "parts", "pairs P", "true connections", "faults", "problem")
        for obj in objects:
            table.add_row(obj.name, str(obj.n_parts), str(obj.n_pairs), str(len(obj.connections)), str(len(obj.faults)),
                          Text(obj.problem))
    print_table(table)


@app.command("show")
def show_command(obj_name: str = typer.Argument(..., metavar="OBJECT", help="Catalogue name or object file.")) -> None:
    """Print an object's parts, functions, ground truth and causal models.

    Every text from the object file is printed as plain text (``Text``, ``markup=False``): a part
    named ``[/bold]`` is shown, not interpreted as rich markup.
    """
    obj = load_object(obj_name)
    say = console.print
    say(Text.assemble((obj.name, "bold"), f" ({obj.display_name}): {obj.function}"))
    table = Table("part", "function", "aliases")
    for part in obj.parts:
        aliases = sorted(k for k, v in obj.aliases.items() if v == part and k != part.lower())
        table.add_row(Text(part), Text(obj.part_functions[part]), Text(", ".join(aliases)))
    say(table)
    say(Text("Assembly", "bold"))
    say("  true connections: " + ", ".join(sorted(a.label for a in obj.connections)), markup=False)
    for name, model in obj.causal_models.get(Task.ASSEMBLY, {}).items():
        say(f"  causal model {name}: " + ", ".join(sorted(a.label for a in model.attributes)), markup=False)
    say(Text("Troubleshooting", "bold"))
    say(f"  problem: {obj.problem}", markup=False)
    say("  fault locations: " + ", ".join(f.label for f in obj.faults), markup=False)
    for name, model in obj.causal_models.get(Task.TROUBLESHOOTING, {}).items():
        say(f"  causal model {name}: " + ", ".join(sorted(a.label for a in model.attributes)), markup=False)


@app.command("references")
def references_command(
    alpha: float = typer.Option(DEFAULT_ALPHA, help="α of the HCM prior."),
) -> None:
    """Exact expected rewards of greedy (HCM prior) and random play, for every object and task."""
    from causalplan.planners.options import AlphaOption

    alpha = AlphaOption.validated("--alpha", {"alpha": alpha}).alpha
    table = Table(
        "object", "task", "max", "greedy+hcm", "%", "random", "%", "max (Basu)", "greedy (Basu)", "random (Basu)",
        title="Closed-form references (paper units, then Basu et al. 2025 units)",
    )
    for name in CATALOGUE:
        obj = load_object(name)
        for task in Task:
            ref = references(obj, task, alpha)
            g, r = ref.greedy, ref.random
            table.add_row(
                name, str(task), f"{g.max_reward:g}", f"{g.reward:.2f}", f"{g.reward_pct:.1f}", f"{r.reward:.2f}",
                f"{r.reward_pct:.1f}", f"{g.basu_max_reward:g}", f"{g.basu_reward:.2f}", f"{r.basu_reward:.2f}",
            )
    print_table(table)
