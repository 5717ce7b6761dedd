"""The assistant's plain words: actions, answers, likely causes and reasons made from the causal model.

What a person reads by default says "Try this", "most likely causes" and percentages; the words of
the paper ("case", "attribute", "belief") are kept for ``--explain`` (terminal) and the web page's
details disclosure (:mod:`causalplan.assist.explain`).
"""

from __future__ import annotations

import re
import shutil
import textwrap
from collections.abc import Iterable, Sequence

from causalplan.objects import Attribute, CausalModel, ObjectModel, Task
from causalplan.pomdp.actions import CONNECT, INSPECT, REPLACE, Action, InvalidAction

#: What a person may answer, by key (the words are accepted too).
KEYS = {"y": "yes", "n": "no", "s": "skip", "d": "done", "u": "undo", "w": "why", "q": "quit"}
#: Answers that are steps (stored); the rest are commands.
STEP_ANSWERS = ("y", "n", "s", "d")
#: How many causes (or connections) a step lists.
TOP = 6
#: Between a cause and its percentage: a line is never wrapped inside "Cord 48 %".
NBSP = "\u00a0"


def parse_key(text: str | None) -> str | None:
    """The answer key of a typed line (``y``, ``Yes``, `` n ``...), or None if it is not one."""
    word = (text or "").strip().lower()
    for key, name in KEYS.items():
        if word in (key, name, f"[{key}]"):
            return key
    return None


def part_words(part: str) -> str:
    return part.replace("_", " ")


def plain_action(action: Action | InvalidAction | str) -> str:
    """``Replace the Lightbulb.``, ``Connect the Cord and the Plug.``, ``Inspect the Cord and the
    Lightbulb where they meet, and correct them if necessary.``"""
    if isinstance(action, str):
        return action
    if isinstance(action, InvalidAction):
        return f"(no valid action: {action.reason})"
    names = [f"the {part_words(p)}" for p in action.parts]
    if action.verb == REPLACE:
        return f"Replace {names[0]}."
    if action.verb == CONNECT:
        return f"Connect {' and '.join(names)}."
    if action.verb == INSPECT:
        return f"Inspect {' and '.join(names)} where they meet, and correct them if necessary."
    return str(action)


def plain_label(label: str, task: Task | str) -> str:
    """An attribute label for a person: ``Lamp body``, ``Cord–Lightbulb joint`` (troubleshooting) or
    ``Cord and Lightbulb`` (assembly)."""
    parts = [part_words(p) for p in label.split("-")]
    if len(parts) == 1:
        return parts[0]
    return f"{parts[0]}–{parts[1]} joint" if Task(task) is Task.TROUBLESHOOTING else " and ".join(parts)


def question(task: Task | str) -> str:
    done = " / [d]one (it worked and the object is complete)" if Task(task) is Task.ASSEMBLY else ""
    return f"did it work? [y]es{done} / [n]o / [s]kip (not now) / [u]ndo / [w]hy / [q]uit"


def percentages(values: Sequence[tuple[str, float]]) -> list[tuple[str, int]]:
    """``values`` normalised to whole percentages that add up to 100 (largest remainder)."""
    total = sum(max(v, 0.0) for _, v in values)
    if total <= 0:
        return [(k, 0) for k, _ in values]
    exact = [100.0 * max(v, 0.0) / total for _, v in values]
    whole = [int(x) for x in exact]
    order = sorted(range(len(exact)), key=lambda i: (-(exact[i] - whole[i]), i))
    for i in order[: 100 - sum(whole)]:
        whole[i] += 1
    return [(k, w) for (k, _), w in zip(values, whole, strict=True)]


def likely_line(task: Task | str, chances: Sequence[tuple[str, float]], top: int = TOP) -> str | None:
    """``Most likely causes: Cord 33 %, Lightbulb 33 %, …`` — troubleshooting: the fault locations
    left, normalised to 100 % (exactly one is the fault); assembly: each connection's own chance."""
    if not chances:
        return None
    ranked = sorted(chances, key=lambda kv: -kv[1])
    if Task(task) is Task.TROUBLESHOOTING:
        shown = percentages(ranked)[:top]
        rest = len(ranked) - len(shown)
        tail = f", {rest} more" if rest > 0 else ""
        return "Most likely causes: " + ", ".join(f"{plain_label(k, task)}{NBSP}{p}{NBSP}%" for k, p in shown) + tail
    shown_a = ranked[:top]
    return "Most likely to connect: " + ", ".join(f"{plain_label(k, task)}{NBSP}{round(100 * v)}{NBSP}%"
                                                  for k, v in shown_a)


def model_words(obj: ObjectModel, task: Task | str, hcm: CausalModel, attribute: Attribute) -> str:
    """Why the causal model points at ``attribute``, in words made from the object file:
    ``the Cord supplies electricity; a fault there explains "no light is being produced"``."""
    task = Task(task)
    what = [f"the {part_words(p)} {_verb_phrase(obj.part_functions.get(p, ''))}".rstrip() for p in attribute.parts]
    listed = attribute in hcm.attributes
    if task is Task.TROUBLESHOOTING:
        problem = obj.problem.strip().rstrip(".").lower()
        where = "there" if len(attribute.parts) == 1 else "where they meet"
        if listed:
            return f"{' and '.join(what)}; the causal model names a fault {where} as a cause of \"{problem}\""
        return (f"{' and '.join(what)}; the causal model does not name it, "
                f"but the causes it names were ruled out or set aside")
    if listed:
        return f"{' and '.join(what)}; the causal model expects them to connect"
    return f"{' and '.join(what)}; the causal model does not expect this connection, but the ones it expects were tried"


def _verb_phrase(function: str) -> str:
    """A part's function as a verb phrase: ``Supply electricity`` → ``supplies electricity``."""
    text = function.strip().rstrip(".")
    if not text:
        return ""
    first, _, rest = text.partition(" ")
    word = first.lower()
    if word.endswith(("s", "sh", "ch", "x", "z", "o")):
        verb = word + "es"
    elif word.endswith("y") and len(word) > 1 and word[-2] not in "aeiou":
        verb = word[:-1] + "ies"
    else:
        verb = word + "s"
    return f"{verb} {rest}" if rest else verb


def whole_sentences(text: str) -> str | None:
    """``text`` up to its last complete sentence (an answer cut at the token limit loses the cut part)."""
    text = " ".join(text.split())
    if not text:
        return None
    if text[-1] in ".!?":
        return text
    cut = max(text.rfind(". "), text.rfind("! "), text.rfind("? "))
    return text[: cut + 1] if cut > 0 else None


def names_action(reason: str, obj: ObjectModel, action: Action) -> bool:
    """Whether an LLM's reason argues for ``action``: it names one of the action's parts (its name, an
    alias, or a word of four letters or more of it: "bulb" for the Lightbulb — not a word of the
    problem it restates: "light" in "No light is being produced") and no other part."""
    problem = set(re.findall(r"[a-z]+", obj.problem.lower()))
    words = {w for w in re.findall(r"[a-z]+", reason.lower()) if len(w) >= 4 and w not in problem}
    text = reason.lower()

    def named(part: str) -> bool:
        names = {part.lower(), part_words(part).lower(), *(a for a, p in obj.aliases.items() if p == part)}
        if any(n in text for n in names):
            return True
        flat = part.lower().replace("_", "")
        return any(w in flat for w in words)

    mine = set(action.parts)
    if not any(named(p) for p in mine):
        return False
    others = [p for p in obj.parts if p not in mine and p.lower() in text]
    return not others


def wrap(lines: Iterable[str], indent: str = "   ", width: int | None = None) -> list[str]:
    """Each line wrapped to ``width`` (the terminal's columns by default), continuation lines indented."""
    width = width or shutil.get_terminal_size((100, 24)).columns
    out: list[str] = []
    for line in lines:
        lead = line[: len(line) - len(line.lstrip(" "))]
        out += textwrap.wrap(line, width=max(20, width - 1), initial_indent="", subsequent_indent=lead + indent,
                             break_long_words=False, break_on_hyphens=False) or [""]
    return out
