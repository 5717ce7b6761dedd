"""A planner plugin for causalplan: Thompson sampling over a Beta belief in each attribute.

Each attribute a (a part to replace, a pair to connect) has a Beta(s_a, f_a) belief that it is true,
starting from the causal model: Beta(wα, w(1 − α)) for an attribute of the HCM, Beta(w(1 − α), wα)
elsewhere (``prior: none``: Beta(w/2, w/2) everywhere). Each step draws θ_a ~ Beta(s_a, f_a) for every
untried attribute and acts on argmax θ_a; the attribute tried leaves the candidates (what the outcome
says about it is final in both tasks). All randomness comes from the episode's generator.

Installed (``pip install -e examples/plugins/causalplan-thompson``), it is the planner ``thompson``:
``causalplan planners thompson``, ``causalplan run --planner thompson -o weight=4``, or
``{name: thompson, options: {alpha: 0.8}}`` in an experiment config. See docs/plugins.md.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, Literal

import numpy as np
from pydantic import Field

from causalplan.options import Options
from causalplan.planners.base import Decision
from causalplan.planners.record import Step
from causalplan.planners.registry import PlannerInfo
from causalplan.pomdp.problem import Problem, StepOutcome


class ThompsonOptions(Options):
    """The planner's options: checked by causalplan before the planner is built (one-line errors)."""

    alpha: float = Field(0.9, ge=0.0, le=1.0, description="α: prior mean of an attribute of the causal model.")
    weight: float = Field(2.0, gt=0.0, description="w: pseudo-counts of the Beta prior (larger: surer of the HCM).")
    prior: Literal["hcm", "none"] = Field("hcm", description="The prior: from the causal model, or flat.")


class ThompsonPolicy:
    """One episode: the Beta parameters of the untried attributes."""

    def __init__(self, problem: Problem, options: ThompsonOptions, rng: np.random.Generator):
        self.problem = problem
        self.rng = rng
        hcm = problem.hcm_attributes() if options.prior == "hcm" else frozenset()
        w, a = options.weight, options.alpha
        mean = {att: (a if att in hcm else 1.0 - a) if options.prior == "hcm" else 0.5 for att in problem.attributes}
        # a Beta parameter must be > 0: α = 1 or 0 gives an (almost) certain prior
        self.beta = {att: (max(w * m, 1e-9), max(w * (1.0 - m), 1e-9)) for att, m in mean.items()}
        self.untried = list(problem.attributes)  # in the problem's order: draws are repeatable

    def decide(self, history: Sequence[Step]) -> Decision:
        draws = [self.rng.beta(*self.beta[att]) for att in self.untried]
        best = self.untried[int(np.argmax(draws))]
        # a plain mapping as the decision log is stored with the step (causalplan keeps it as an ExtraLog)
        return Decision(self.problem.action_for(best), {"theta": round(float(max(draws)), 6)})

    def observe(self, decision: Decision, outcome: StepOutcome) -> None:
        attribute = getattr(decision.action, "attribute", None)
        if attribute in self.untried:
            self.untried.remove(attribute)


class ThompsonPlanner:
    """The planner: a configuration; ``start`` gives each episode a fresh policy."""

    name = "thompson"

    def __init__(self, **options: Any):
        self.options = ThompsonOptions(**options)  # causalplan has checked them already

    def start(self, problem: Problem, rng: np.random.Generator) -> ThompsonPolicy:
        return ThompsonPolicy(problem, self.options, rng)

    def settings(self) -> dict[str, Any]:
        """Stored with every episode: the options it ran with."""
        return self.options.model_dump()


#: What the entry point names. ``factory`` as "module:callable" keeps the listing from importing the planner.
PLANNER = PlannerInfo(
    name="thompson",
    factory="causalplan_thompson:ThompsonPlanner",
    options=ThompsonOptions,
    description="Thompson sampling over Beta beliefs in the attributes, from the causal-model prior (a plugin).",
    uses_hcm=True,
)
