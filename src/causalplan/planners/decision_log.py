"""Render a step's decision log in the style of the paper's Fig. 8 (for ``causalplan run``).

The step's log is typed (:mod:`causalplan.planners.record`); the belief shown is replayed
from the episode's prior (:func:`~causalplan.planners.record.replay_beliefs`), since steps
store only the belief change.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from causalplan.planners.record import EpisodeRecord, ExtraLog, HybridLog, LLMLog, POMCPLog, Step, StepBelief, iter_beliefs
from causalplan.pomdp.reward import StepKind
from causalplan.untrusted import printable

_CASE_LINES = {
    1: "suggested action invalid (already tried or not an action of this object). Returning action with highest belief",
    2: "conflict with causal model. updated belief",
    3: "suggested action agrees with the causal model",
}


def format_belief(belief: Mapping[str, float]) -> str:
    """``{'Backplate-Lamp_body': 0.1, ..., 'Cord': 0.9}`` with values to 4 significant digits."""
    return "{" + ", ".join(f"'{k}': {float(v):.4g}" for k, v in belief.items()) + "}"


def has_llm_log(step: Step) -> bool:
    """Whether the step carries an LLM call (``llm`` and ``llm+hcm``), which :func:`format_step` renders in full."""
    return isinstance(step.info, LLMLog | HybridLog)


def format_step(step: Step, belief: StepBelief | None = None) -> str:
    """The decision log of one step: the LLM's answer, the case and belief (``llm+hcm``; ``belief``
    is the step's replayed belief), the final action and the observation. Steps without an LLM log
    render the final action and the observation."""
    info = step.info
    lines = [f"STEP {step.step}:"]
    llm = info.llm if isinstance(info, LLMLog | HybridLog) else None
    if llm is not None:
        lines.append(printable(llm.raw.strip(), lines=True) or "(empty answer)")  # the server's text: escaped
        cost = [f"{llm.prompt_tokens} prompt tokens"]
        if llm.cached_prompt_tokens is not None:
            cost.append(f"{llm.cached_prompt_tokens} from KV cache")
        cost.append(f"{llm.completion_tokens} completion tokens")
        cost.append("cache hit" if llm.cache_hit else f"{float(llm.latency_s or 0):.2f} s")
        lines.append(f"next step suggested by LLM: {printable(llm.parsed_action)} [{llm.failure}; {', '.join(cost)}]")
        samples = getattr(info, "samples", None)
        if samples:  # samples: k > 1; absent from the paper's single-answer log
            named = "; ".join(f"{printable(c.parsed_action)} [{c.failure}]" for c in samples)
            lines.append(f"{len(samples)} answers, selection {getattr(info, 'selection', None)}: {named}")
    hybrid = info if isinstance(info, HybridLog) else None
    after = belief.after if belief is not None else {}
    if hybrid is not None:
        case = hybrid.case
        lines.append(_CASE_LINES.get(case, f"case {case}"))
        if case == 2 and llm is not None:
            lines.append(f"B({hybrid.updated}) <- (B + beta)/2 with beta = {float(llm.beta or 0):.4g} ({llm.beta_source})")
            lines.append(f"Updated belief: {format_belief(after)}")
        elif case == 1:
            lines.append(f"current belief: {format_belief(after)}")
        if case in (1, 2) and step.attribute:
            lines.append(f"New Action to be taken: {step.attribute}")
    final = info.final_action if isinstance(info, LLMLog | HybridLog) else step.action
    lines.append(f"Final action taken: {final}")
    if hybrid is not None:
        remaining = {k: v for k, v in after.items() if k != step.attribute}
        lines.append(f"Updated belief:\n{format_belief(remaining)}")
    outcome = "Success" if step.observation else "Failure"
    if step.kind != StepKind.NEW:
        outcome += f" ({step.kind} action: a wasted step)"
    lines.append(outcome)
    return "\n".join(lines)


def format_episode(record: EpisodeRecord) -> str:
    """Every step's decision log, separated by blank lines (the whole of Fig. 8 for its episode)."""
    return "\n\n".join(format_step(step, belief) for step, belief in iter_beliefs(record))


def log_mapping(step: Step, belief: StepBelief | None = None) -> dict[str, Any]:
    """The step's decision log as the mapping the HTML report's log shows: the log's fields (no
    ``type``), with the belief change shown as B before and after the step's update
    (``belief_before`` / ``belief_after``, replayed) and the case-2 attribute as ``updated``."""
    info = step.info
    # POMCP logs only what applies (a uniform step after the particles ran out has no value or visits)
    data = info.model_dump(mode="json", exclude={"type", "update", "filtered"}, exclude_defaults=isinstance(info, POMCPLog))
    if isinstance(info, ExtraLog):
        return dict(info.values)
    if isinstance(info, HybridLog):
        data = {"llm": data["llm"], "case": info.case, "updated": info.updated, "final_action": info.final_action}
        if belief is not None:
            data = {"belief_before": belief.before, "belief_after": belief.after, **data}
    if isinstance(info, LLMLog | HybridLog):  # k answers, the rule, p_LLM — only when there are any
        for key in ("samples", "selection", "distribution"):
            data.pop(key, None)
        if info.selection is not None:
            data["selection"] = info.selection
        if info.samples:
            data["samples"] = [f"{c.parsed_action} [{c.failure}]" for c in info.samples]
        if info.distribution:
            top = sorted(info.distribution.items(), key=lambda kv: -kv[1])[:5]
            data["p_LLM (top 5)"] = dict(top)
    return data
