"""Render a step's decision log in the style of the paper's Fig. 8 (for ``causalplan run``)."""

from __future__ import annotations

from typing import Any

from causalplan.pomdp.reward import StepKind
from causalplan.pomdp.trajectory import Step

_CASE_LINES = {
    1: "suggested action invalid (already tried or not an action of this object). Returning action with highest belief",
    2: "conflict with causal model. updated belief",
    3: "suggested action agrees with the causal model",
}


def format_belief(belief: dict[str, Any]) -> str:
    """``{'Backplate-Lamp_body': 0.1, ..., 'Cord': 0.9}`` with values to 4 significant digits."""
    return "{" + ", ".join(f"'{k}': {float(v):.4g}" for k, v in belief.items()) + "}"


def format_step(step: Step) -> str:
    """The decision log of one step: the LLM's answer, the case and belief (``llm+hcm``), the
    final action and the observation. Steps without an LLM log render as one line."""
    info = step.info or {}
    lines = [f"STEP {step.step}:"]
    llm = info.get("llm") if isinstance(info.get("llm"), dict) else None
    if llm is not None:
        lines.append(str(llm.get("raw", "")).strip() or "(empty answer)")
        cost = [f"{llm.get('prompt_tokens', 0)} prompt tokens"]
        if llm.get("cached_prompt_tokens") is not None:
            cost.append(f"{llm['cached_prompt_tokens']} from KV cache")
        cost.append(f"{llm.get('completion_tokens', 0)} completion tokens")
        cost.append("cache hit" if llm.get("cache_hit") else f"{float(llm.get('latency_s') or 0):.2f} s")
        lines.append(f"next step suggested by LLM: {llm.get('parsed_action')} [{llm.get('status')}; {', '.join(cost)}]")
    case = info.get("case")
    if case is not None:
        lines.append(_CASE_LINES.get(int(case), f"case {case}"))
        if case == 2:
            beta = llm.get("beta") if llm else None
            source = llm.get("beta_source") if llm else None
            lines.append(f"B({info.get('updated')}) <- (B + beta)/2 with beta = {float(beta or 0):.4g} ({source})")
            lines.append(f"Updated belief: {format_belief(info.get('belief_after', {}))}")
        elif case == 1:
            lines.append(f"current belief: {format_belief(info.get('belief_after', {}))}")
        if case in (1, 2) and step.attribute:
            lines.append(f"New Action to be taken: {step.attribute}")
    lines.append(f"Final action taken: {info.get('final_action', step.action)}")
    if case is not None:
        after = {k: v for k, v in info.get("belief_after", {}).items() if k != step.attribute}
        lines.append(f"Updated belief:\n{format_belief(after)}")
    outcome = "Success" if step.observation else "Failure"
    if step.kind != StepKind.NEW:
        outcome += f" ({step.kind} action: a wasted step)"
    lines.append(outcome)
    return "\n".join(lines)
