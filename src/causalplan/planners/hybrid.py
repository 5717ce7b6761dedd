"""The hybrid planner ``llm+hcm`` (paper §3.3, docs/design.md#hybrid): the LLM's suggestion weighed by a
human causal model (HCM) through a factored belief.

B starts as the HCM prior: B(att) = α if att ∈ HCM, else 1 − α. Each step LLM_a ← LLM and
att ← the attribute LLM_a acts on:

1. att ∉ B (already tried, hallucinated, unparseable)  →  Final_a = Greedy_π(B)
2. att ∈ B, att ∉ HCM  →  B(att) ← (B(att) + β) / 2 (the update persists: the same
   suggestion made again raises it again, Fig. 8: 0.1 → 0.4 → 0.55), then Final_a = Greedy_π(B)
3. att ∈ B, att ∈ HCM  →  Final_a = LLM_a

Final_a is executed; B is filtered (att of Final_a leaves it); the next prompt's history
shows Final_a and its observation. β is fixed (0.7) or the mean token probability of the
answer (``beta="logprobs"``).

Inference-time options (off by default): ``samples: k`` answers, of which ``selection`` picks the one the
cases apply to (``hcm`` has already made every answer's case-2 update: the chosen one's is the
log's ``update``, the others ``more_updates``); ``policy: score`` takes p_LLM's argmax as the
suggestion, or with ``selection: product`` acts on argmax B · p_LLM^τ (:meth:`HybridPolicy._decide_scored`).
Each answer's failure class is logged; a valid new answer that case 2 replaced is ``ok-but-overridden``.

Decision log: :class:`~causalplan.planners.record.HybridLog` — the LLM call, the case, the
case-2 update (``attribute: before → after``) and the filtered attribute; B itself is replayed
from the episode's prior (:func:`~causalplan.planners.record.replay_beliefs`).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from causalplan.llm.parsing import FailureClass
from causalplan.planners.base import Decision
from causalplan.planners.evolve import evolved_hcm
from causalplan.planners.greedy import initial_belief
from causalplan.planners.llm import LLMPlannerBase, LLMPolicyBase, distribution, select_answer
from causalplan.planners.options import HybridOptions
from causalplan.planners.record import BeliefUpdate, HybridLog, Step
from causalplan.pomdp.actions import Action
from causalplan.pomdp.belief import TIE_BREAKERS
from causalplan.pomdp.problem import Problem, StepOutcome

CASE_NOT_IN_BELIEF = 1
CASE_NOT_IN_HCM = 2
CASE_IN_HCM = 3


class HybridPolicy(LLMPolicyBase):
    def __init__(self, planner: HybridPlanner, problem: Problem, rng: np.random.Generator):
        super().__init__(planner, problem, rng)
        weight = planner.evolve_weight if planner.evolve else None
        self.hcm = evolved_hcm(problem, planner.alpha, weight) if weight is not None else problem.hcm_attributes()
        self.belief = initial_belief(problem, "hcm", planner.alpha, weight)
        self.tie_break = TIE_BREAKERS[planner.tie_break]

    def decide(self, history: Sequence[Step]) -> Decision:
        p = self.planner
        if p.scorer is not None:
            return self._decide_scored()
        answers = self.ask_all()
        # selection picks the answer the cases apply to; hcm has already made the
        # case-2 update of every answer (the chosen one's is logged as ``update``, the rest as more_updates)
        chosen = select_answer(answers, p.selection, belief=self.belief if p.selection == "hcm" else None, hcm=self.hcm)
        answer = answers[chosen.index if chosen.index is not None else 0]
        more = list(chosen.updates)
        attribute = answer.parsed.attribute
        update = None
        if attribute is None or attribute not in self.belief:
            case = CASE_NOT_IN_BELIEF
            final = self.problem.action_for(self.belief.greedy(self.rng, self.tie_break))
        elif attribute not in self.hcm:
            case = CASE_NOT_IN_HCM
            mine = [i for i, u in enumerate(more) if u.attribute == attribute.label]
            if mine:  # updated by the selection already
                update = more.pop(mine[-1])
            else:
                before = self.belief[attribute]
                after = self.belief.average_with(attribute, answer.beta)
                update = BeliefUpdate(attribute=attribute.label, before=before, after=after)
            final = self.problem.action_for(self.belief.greedy(self.rng, self.tie_break))
        else:
            case = CASE_IN_HCM
            assert isinstance(answer.parsed.action, Action)
            final = answer.parsed.action
        # a valid new answer that case 2 replaced by another action (FailureClass docstring)
        overridden = case == CASE_NOT_IN_HCM and final.attribute != attribute
        info = HybridLog(
            llm=answer.log(FailureClass.OK_BUT_OVERRIDDEN if overridden else None),
            case=case,
            update=update,
            filtered=final.attribute.label,
            final_action=str(final),
            more_updates=more,
            samples=[a.log() for a in answers] if len(answers) > 1 else [],
            selection=p.selection if len(answers) > 1 or p.selection != "first" else None,
        )
        return Decision(final, info)

    def _decide_scored(self) -> Decision:
        """Option ``policy: score``. ``selection: product``: act on argmax B(att(a)) · p_LLM(a)^τ over the
        untried actions (ties: the first), no belief update; logged as case 3 when that is p_LLM's own
        argmax, else case 2 with the answer ``ok-but-overridden``. Other selections: p_LLM's argmax is the
        LLM's suggestion and the paper's cases apply to it (it is always valid and new: case 2 or 3)."""
        p = self.planner
        scored, actions, probs = self.score()
        suggested = scored.parsed.attribute
        assert isinstance(scored.parsed.action, Action) and suggested is not None
        update = None
        final: Action
        if p.selection == "product":
            value = [self.belief[a.attribute] * q**p.tau for a, q in zip(actions, probs, strict=True)]
            final = actions[max(range(len(actions)), key=lambda i: (value[i], -i))]
            case = CASE_IN_HCM if final.attribute == suggested else CASE_NOT_IN_HCM
        elif suggested not in self.hcm:
            case = CASE_NOT_IN_HCM
            before = self.belief[suggested]
            after = self.belief.average_with(suggested, scored.beta)
            update = BeliefUpdate(attribute=suggested.label, before=before, after=after)
            final = self.problem.action_for(self.belief.greedy(self.rng, self.tie_break))
        else:
            case, final = CASE_IN_HCM, scored.parsed.action
        overridden = final.attribute != suggested
        info = HybridLog(
            llm=scored.log(FailureClass.OK_BUT_OVERRIDDEN if overridden else None), case=case, update=update,
            filtered=final.attribute.label, final_action=str(final), distribution=distribution(actions, probs),
            selection=p.selection if p.selection == "product" else "argmax p_LLM",
        )
        return Decision(final, info)

    def observe(self, decision: Decision, outcome: StepOutcome) -> None:
        action = decision.action
        assert isinstance(action, Action)
        self.belief.filter(action.attribute)
        self.record(str(action), action, outcome)


class HybridPlanner(LLMPlannerBase):
    """``llm+hcm``: see the module docstring; options as :class:`~causalplan.planners.llm.LLMPlannerBase`."""

    name = "llm+hcm"
    options_model = HybridOptions

    def settings(self) -> dict[str, Any]:
        evolve = {"evolve": True, "evolve_weight": self.evolve_weight} if self.evolve else {}
        return {**super().settings(), **evolve}

    def start(self, problem: Problem, rng: np.random.Generator) -> HybridPolicy:
        return HybridPolicy(self, problem, rng)
