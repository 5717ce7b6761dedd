"""Object assembly as a POMDP (paper §3.1.1; Basu et al. 2025).

Description
    Connect pairs of parts, one pair per step, until every true connection is found.
State space S
    Which pairs were tried and which connected; whether assembly is complete.
Action space A
    ``Connect(a, b)`` for every unordered pair: P = n(n-1)/2 actions.
Observation Ω
    Success iff (a, b) is a true connection (deterministic).
Transition T
    Deterministic: the pair is marked tried (and found if it connected).
Rewards R
    -1 per step; the step that finds the last true connection gives +(P + n) instead.
Episode end
    Every true connection found (terminal), or P steps (truncated).
"""

from __future__ import annotations

from dataclasses import dataclass

from causalplan.objects.attribute import Attribute, Task
from causalplan.objects.causal_model import CausalModel
from causalplan.objects.object_model import EXPERT, ObjectModel
from causalplan.pomdp.actions import CONNECT, Action
from causalplan.pomdp.problem import Problem


@dataclass(frozen=True)
class AssemblyProblem(Problem):
    def action_for(self, attribute: Attribute) -> Action:
        return Action(CONNECT, attribute.parts)

    @property
    def verbs(self) -> tuple[str, ...]:
        return (CONNECT,)


def assembly_problem(obj: ObjectModel, causal_model: CausalModel | str = EXPERT) -> AssemblyProblem:
    """The assembly POMDP of ``obj``; the truth is its ground-truth connections."""
    hcm = obj.causal_model(Task.ASSEMBLY, causal_model) if isinstance(causal_model, str) else causal_model
    return AssemblyProblem(object=obj, task=Task.ASSEMBLY, truth=obj.connections, causal_model=hcm)
