"""The planning prompts of paper §3.2: Figure 1 (assembly) and the troubleshooting prompt of Fig. 8.

A prompt is two chat messages. The system message is the static text — [Task Description],
[ACTION options:], [Output rules and instructions:] — and the user message holds Parts, Part
functions, Problem (troubleshooting), Status and History, with the history last. Successive
prompts of an episode therefore share everything up to the newest history entry, which a
local model's KV cache reuses (docs/design.md#prompts).

History entries read::

    STEP 1:
    ACTION: Replace(Cord)
    OBSERVATION: Failure
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass

from causalplan.objects.attribute import Task
from causalplan.objects.object_model import ObjectModel
from causalplan.pomdp.actions import CONNECT, INSPECT, REPLACE

from .backends.base import Message


@dataclass(frozen=True)
class HistoryEntry:
    """One executed step as the prompt shows it: the action text and whether it succeeded."""

    action: str
    success: bool


ANSWER_FORMAT = '{"reasoning": "<your reasoning>", "next_step": {"action": "<action name>", "parts": ["<part>", ...]}}'

#: The answer format and the reasoning rule per reasoning mode (planner option ``reasoning``;
#: ``full`` is the paper's prompt, unchanged).
ANSWER_FORMATS = {
    "full": ANSWER_FORMAT,
    "short": '{"reasoning": "<a few words>", "next_step": {"action": "<action name>", "parts": ["<part>", ...]}}',
    "none": '{"next_step": {"action": "<action name>", "parts": ["<part>", ...]}}',
}
_REASONING_RULES = {
    "full": "2. Explain your reasoning.\n3. Provide an action based on your reasoning keeping in mind the action format.",
    "short": "2. Explain your reasoning in a few words (at most 40 characters).\n"
    "3. Provide an action based on your reasoning keeping in mind the action format.",
    "none": "2. Do not explain your reasoning: give the action only.\n3. Provide an action keeping in mind the action format.",
}

_ASSEMBLY_TASK = """\
[Task Description]: You are currently helping the user assemble a {obj}. The user will provide the list of parts \
in the object, the functions of each part and the function of the object as a whole, the history of assembling the \
object, and the current status of assembly.

This history is essentially the list of actions taken to assemble the object and the corresponding feedback \
received on whether or not that particular action was successful.

At each time step you are to suggest a single plausible action to further the assembly task, considering the \
history. The user will attempt the action you suggest in the real-world at each time step and will give you \
feedback on whether the action succeeded or failed. Use the feedback to update your understanding of what the real \
assembly structure looks like. Provide a different suggestion to the user at the next time step.

Your goal is to provide suggestions that allows the user to complete assembly of the object in as few steps as \
possible. Repeating a suggestion is illegal. Outputting a suggestion that you have given before will incur heavy \
penalty, so avoid it at all costs.

[ACTION options:]

You are allowed to suggest an action in the following format:

"{connect}(part a, part b)" - This action asks the user to connect parts a and b together.

"part a" and "part b" should be parts from the "Parts" list provided by the user.

The order of parts does not matter, (i.e, {connect}(part a, part b) is same as {connect}(part b, part a).

Keep this in mind to avoiding repeating the same instruction.
"""

_TROUBLESHOOTING_TASK = """\
[Task Description]: You are currently helping the user troubleshoot a {obj}. The user will provide the list of \
parts in the object, the functions of each part and the function of the object as a whole, the problem observed, \
the history of troubleshooting the object, and the current status of troubleshooting.

This history is essentially the list of actions taken to troubleshoot the object and the corresponding feedback \
received on whether or not that particular action fixed the problem.

At each time step you are to suggest a single plausible action to further the troubleshooting task, considering \
the history. The user will attempt the action you suggest in the real-world at each time step and will give you \
feedback on whether the action succeeded or failed. Use the feedback to update your understanding of what is \
causing the problem. Provide a different suggestion to the user at the next time step.

Your goal is to provide suggestions that allows the user to find and fix the cause of the problem in as few steps \
as possible. Repeating a suggestion is illegal. Outputting a suggestion that you have given before will incur heavy \
penalty, so avoid it at all costs.

[ACTION options:]

You are allowed to suggest an action in one of the following formats:

"{inspect}(part a, part b)" - This action asks the user to inspect the connection between parts a and b and to \
correct it if necessary.

"{replace}(part a)" - This action asks the user to replace part a.

"part a" and "part b" should be parts from the "Parts" list provided by the user.

The order of parts does not matter, (i.e, {inspect}(part a, part b) is same as {inspect}(part b, part a).

Keep this in mind to avoiding repeating the same instruction.
"""

_OUTPUT_RULES = """
[Output rules and instructions:]

1. Consider the [Task description] described above and [History] received from user and think step by step on \
what is the next most likely step in {doing} the object.
{reasoning_rules}
4. Only include parts provided by the user in the [Parts] list when suggesting actions.
5. Answer with a single JSON object and nothing else, in this format:
{answer}
where "action" is {verbs} and "parts" lists the parts the action names."""

STATUS = {
    Task.ASSEMBLY: "All connections have not been found yet. Assembly In Progress",
    Task.TROUBLESHOOTING: "Error not found yet. Troubleshooting In Progress",
}


def system_prompt(obj: ObjectModel, task: Task | str, reasoning: str = "full") -> str:
    """The static part of the prompt: task description, action options, output rules.

    ``reasoning`` (``full``, the paper's; ``short``; ``none``) sets the answer format and rule 2."""
    task = Task(task)
    if task is Task.ASSEMBLY:
        head = _ASSEMBLY_TASK.format(obj=obj.display_name, connect=CONNECT)
        doing, verbs = "assembling", f'"{CONNECT}"'
    else:
        head = _TROUBLESHOOTING_TASK.format(obj=obj.display_name, inspect=INSPECT, replace=REPLACE)
        doing, verbs = "troubleshooting", f'"{INSPECT}" or "{REPLACE}"'
    return head + _OUTPUT_RULES.format(
        doing=doing, answer=ANSWER_FORMATS[reasoning], verbs=verbs, reasoning_rules=_REASONING_RULES[reasoning]
    )


def part_functions_json(obj: ObjectModel) -> str:
    """``{"Backplate": "Support elevation and stability", ..., "wall lamp (whole object)": "..."}`` (Fig. 8)."""
    functions = {p: obj.part_functions.get(p, "") for p in obj.parts}
    functions[f"{obj.display_name} (whole object)"] = obj.function
    return json.dumps(functions, ensure_ascii=False)


def format_history(history: Sequence[HistoryEntry]) -> str:
    if not history:
        return "No actions have been taken yet."
    return "\n".join(
        f"STEP {k}:\nACTION: {h.action}\nOBSERVATION: {'Success' if h.success else 'Failure'}"
        for k, h in enumerate(history, start=1)
    )


def user_prompt(
    obj: ObjectModel, task: Task | str, history: Sequence[HistoryEntry], untried: Sequence[str] | None = None
) -> str:
    """Parts, Part functions, Problem (troubleshooting), Status and, last, History — then, with
    ``untried`` (planner option ``mask: tried``, remote backends), the actions not tried yet (after the
    history, so the prompts of an episode still share everything before it)."""
    task = Task(task)
    lines = [f"Parts: {', '.join(obj.parts)}", f"Part functions: {part_functions_json(obj)}"]
    if task is Task.TROUBLESHOOTING:
        lines.append(f"Problem: {obj.problem}")
    lines.append(f"Status: {STATUS[task]}")
    text = "\n".join(lines) + "\n\nHistory:\n" + format_history(history)
    if untried is not None:
        text += "\n\nActions not tried yet (suggest one of these): " + "; ".join(untried)
    return text


def build_messages(
    obj: ObjectModel,
    task: Task | str,
    history: Sequence[HistoryEntry],
    reasoning: str = "full",
    untried: Sequence[str] | None = None,
) -> tuple[Message, ...]:
    """The chat messages of one planning step: static system text first, history last (``untried``:
    :func:`user_prompt`)."""
    return (
        Message(role="system", content=system_prompt(obj, task, reasoning)),
        Message(role="user", content=user_prompt(obj, task, history, untried)),
    )


def render(messages: Sequence[Message]) -> str:
    """The messages as one text (for golden files and logs)."""
    return "\n\n".join(f"[{m.role}]\n{m.content}" for m in messages)
