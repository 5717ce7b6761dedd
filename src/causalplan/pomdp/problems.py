"""The problems an experiment cell runs, for either task (the task modules build each one)."""

from __future__ import annotations

from causalplan.objects.attribute import Task
from causalplan.objects.causal_model import CausalModel
from causalplan.objects.object_model import EXPERT, ObjectModel
from causalplan.pomdp.assembly import assembly_problem
from causalplan.pomdp.problem import Problem
from causalplan.pomdp.troubleshooting import troubleshooting_problem


def make_problems(
    obj: ObjectModel,
    task: Task | str,
    faults: list[str] | None = None,
    causal_model: CausalModel | str = EXPERT,
) -> list[Problem]:
    """The problems an experiment cell runs: assembly, the one problem; troubleshooting, one
    problem per fault (all, or those named)."""
    task = Task(task)
    if task is Task.ASSEMBLY:
        return [assembly_problem(obj, causal_model)]
    chosen = faults if faults else [f.label for f in obj.faults]
    return [troubleshooting_problem(obj, f, causal_model) for f in chosen]
