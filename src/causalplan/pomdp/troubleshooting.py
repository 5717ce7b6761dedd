"""Object troubleshooting as a POMDP (paper §3.1.2; Basu et al. 2025).

Description
    An observable malfunction (the object's ``problem``) has one true cause, drawn from the
    object's fault list; find and fix it in as few steps as possible.
State space S
    Which parts and pairs were inspected or replaced; whether the object works again.
Action space A
    ``Inspect_and_correct_if_necessary(a, b)`` for every pair and ``Replace(a)`` for every
    part: P + n actions.
Observation Ω
    Success iff the action addresses the true fault (deterministic).
Transition T
    Deterministic: the attribute is marked tried; the object is fixed if it was the fault.
Rewards R
    -1 per step; the step that fixes the fault gives +(P + n) instead.
Episode end
    Fault fixed (terminal), or P + n steps (truncated).
"""

from __future__ import annotations

from dataclasses import dataclass

from causalplan.errors import FaultError, UnknownPartError, did_you_mean
from causalplan.limits import short_list
from causalplan.objects.attribute import Attribute, Task
from causalplan.objects.causal_model import CausalModel
from causalplan.objects.object_model import EXPERT, ObjectModel
from causalplan.pomdp.actions import INSPECT, REPLACE, Action
from causalplan.pomdp.problem import Problem


@dataclass(frozen=True)
class TroubleshootingProblem(Problem):
    def action_for(self, attribute: Attribute) -> Action:
        return Action(INSPECT if attribute.is_pair else REPLACE, attribute.parts)

    @property
    def verbs(self) -> tuple[str, ...]:
        return (INSPECT, REPLACE)


def _spellings(obj: ObjectModel) -> dict[str, str]:
    """Other names of the fault locations, for "did you mean": a part's aliases and its name with spaces."""
    labels = {f.label for f in obj.faults}
    out = {alias: part for alias, part in obj.aliases.items() if part in labels}
    out.update({part.replace("_", " "): part for part in obj.parts if part in labels})
    return out


def troubleshooting_problem(
    obj: ObjectModel, fault: Attribute | str, causal_model: CausalModel | str = EXPERT
) -> TroubleshootingProblem:
    """The troubleshooting POMDP of ``obj`` with ``fault`` (an attribute or its label) as the true cause."""
    label = fault if isinstance(fault, str) else fault.label
    try:
        fault_attr = obj.parse_attribute(fault) if isinstance(fault, str) else fault
    except UnknownPartError:
        fault_attr = None
    if fault_attr is None or fault_attr not in obj.faults:
        hint = did_you_mean(label, (f.label for f in obj.faults), _spellings(obj))
        raise FaultError(
            f"{obj.name}: {label!r} is not a fault location{hint}; "
            f"choose one of {short_list(f.label for f in obj.faults)}"
        )
    hcm = obj.causal_model(Task.TROUBLESHOOTING, causal_model) if isinstance(causal_model, str) else causal_model
    return TroubleshootingProblem(
        object=obj, task=Task.TROUBLESHOOTING, truth=frozenset({fault_attr}), causal_model=hcm, fault=fault_attr
    )
