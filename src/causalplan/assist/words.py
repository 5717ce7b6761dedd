"""The assistant's plain words: actions, answers, likely causes and reasons made from the causal model.

What a person reads by default says "Try this", "most likely causes" and percentages — one set of
numbers (:func:`shares`) wherever they are shown, tied causes with the same number; the words of the
paper ("case", "attribute", "belief") are kept for ``m`` after a "why", ``--explain`` (terminal) and the
web page's details disclosure (:mod:`causalplan.assist.explain`).
"""

from __future__ import annotations

import re
import shutil
import textwrap
from collections.abc import Iterable, Sequence

from causalplan.objects import Attribute, CausalModel, ObjectModel, Task
from causalplan.pomdp.actions import CONNECT, INSPECT, REPLACE, Action, InvalidAction
from causalplan.pomdp.belief import TIE_TOLERANCE

#: What a person may answer, by key (the words are accepted too).
KEYS = {"y": "yes", "n": "no", "s": "skip", "d": "done", "u": "undo", "w": "why", "m": "more", "q": "quit"}
#: What each key does, for the hint after a line that is not an answer.
KEY_WORDS = {"y": "it worked", "n": "it did not", "d": "it worked and the object is complete",
             "s": "skip: not now, or you cannot tell (offered again later)", "u": "undo the last answer",
             "w": "why this step", "m": "more: the planner's own terms and numbers", "q": "quit (the session is kept)"}
#: Answers that are steps (stored); the rest are commands.
STEP_ANSWERS = ("y", "n", "s", "d")
#: What a person says who cannot tell whether a step worked: read as ``s`` (skip: not now).
UNSURE = ("i don't know", "don't know", "dont know", "i dont know", "do not know", "i do not know", "not sure",
          "i'm not sure", "im not sure", "unsure", "can't tell", "cant tell", "cannot tell", "i can't tell",
          "no idea", "dunno", "idk", "not now", "later")
#: Other words for a key (``details`` for ``m``).
SYNONYMS = {"details": "m", **{phrase: "s" for phrase in UNSURE}}
#: How many causes (or connections) a step lists.
TOP = 6
#: The mark of a cause skipped twice (set aside: listed last, never offered again), and of one skipped once.
SET_ASIDE, SKIPPED = "skipped twice", "skipped for now"
#: Between a cause and its percentage: a line is never wrapped inside "Cord 48 %".
NBSP = "\u00a0"


def parse_key(text: str | None) -> str | None:
    """The answer key of a typed line (``y``, ``Yes``, `` n ``, ``I don't know`` → ``s``...), or None if
    it is not one."""
    word = " ".join((text or "").strip().lower().replace("\u2019", "'").split()).rstrip(".!")
    for key, name in KEYS.items():
        if word in (key, name, f"[{key}]"):
            return key
    return SYNONYMS.get(word)


def keys_hint(allowed: Sequence[str]) -> str:
    """``y = it worked, n = it did not, s = skip: not now, or you cannot tell (…), …`` for the keys ``allowed``."""
    return ", ".join(f"{k} = {KEY_WORDS[k]}" for k in allowed)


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
    return f"did it work? [y]es{done} / [n]o / [s]kip (not now, or can't tell) / [u]ndo / [w]hy / [q]uit"


def tied(a: float, b: float) -> bool:
    """Whether two beliefs are tied (within the planners' tie tolerance)."""
    return abs(a - b) <= TIE_TOLERANCE


def percentages(values: Sequence[tuple[str, float]]) -> list[tuple[str, int]]:
    """``values`` normalised to whole percentages (largest remainder), **tied values getting the same
    number**: the units left after rounding down go to whole groups of tied values, largest remainder
    first, a group only if it fits in what is left and no group with the same rounded-down number was
    passed over (a larger value never shows a smaller number) — so the numbers add up to 100 or a little
    less (three causes tied at a third each are 33 % each, not 34, 33, 33: a tie is shown as a tie)."""
    total = sum(max(v, 0.0) for _, v in values)
    if total <= 0:
        return [(k, 0) for k, _ in values]
    groups: list[list[int]] = []
    for i, (_, v) in enumerate(values):
        for group in groups:
            if tied(values[group[0]][1], v):
                group.append(i)
                break
        else:
            groups.append([i])
    exact = [100.0 * max(v, 0.0) / total for _, v in values]
    whole = [int(x) for x in exact]
    left = 100 - sum(whole)
    passed: set[int] = set()  # the rounded-down numbers of groups passed over
    for group in sorted(groups, key=lambda g: (-(exact[g[0]] - whole[g[0]]), g[0])):
        if exact[group[0]] - whole[group[0]] <= 1e-9:
            break
        if len(group) > left or whole[group[0]] in passed:
            passed.add(whole[group[0]])
            continue
        for i in group:
            whole[i] += 1
        left -= len(group)
    return [(k, w) for (k, _), w in zip(values, whole, strict=True)]


def ranked(chances: Sequence[tuple[str, float]], first: str | None = None) -> list[tuple[str, float]]:
    """``chances`` most likely first; among tied ones, ``first`` (the step shown) first, then their order."""
    order = {k: i for i, (k, _) in enumerate(chances)}
    top = max((v for k, v in chances if k == first), default=None)
    return sorted(chances, key=lambda kv: (-(top if top is not None and tied(kv[1], top) else kv[1]),
                                           kv[0] != first, order[kv[0]]))


def shares(task: Task | str, chances: Sequence[tuple[str, float]], first: str | None = None) -> list[tuple[str, int]]:
    """What the person reads for each cause (connection), most likely first: troubleshooting, the fault
    locations left as shares of 100 (:func:`percentages`: exactly one of them is the fault); assembly,
    each connection's own belief in %. The one set of numbers the step's view, "why" and the web page show."""
    order = ranked(chances, first)
    if Task(task) is Task.TROUBLESHOOTING:
        return percentages(order)
    return [(k, round(100 * v)) for k, v in order]


def likely_line(task: Task | str, chances: Sequence[tuple[str, float]], top: int = TOP, *, first: str | None = None,
                marks: dict[str, str] | None = None) -> str | None:
    """``Most likely causes: Cord 33 %, Lightbulb 33 %, …`` (:func:`shares`; ``first``: the step's cause,
    first among those tied with it; ``marks``: a word after a cause, ``(skipped for now)``)."""
    if not chances:
        return None
    marks = marks or {}
    shown = aside_last(shares(task, chances, first), marks)
    kept = [(k, p) for k, p in shown if marks.get(k) != SET_ASIDE]

    def one(k: str, p: int) -> str:
        mark = f" ({marks[k]})" if k in marks else ""
        return f"{plain_label(k, task)}{NBSP}{p}{NBSP}%{mark}"

    listed = kept[:top] + [(k, p) for k, p in shown if marks.get(k) == SET_ASIDE]
    rest = len(shown) - len(listed)
    tail = f", {rest} more" if rest > 0 else ""
    head = "Most likely causes: " if Task(task) is Task.TROUBLESHOOTING else "Most likely to connect: "
    return head + ", ".join(one(k, p) for k, p in listed) + tail


def aside_last(shown: list[tuple[str, int]], marks: dict[str, str]) -> list[tuple[str, int]]:
    """The causes set aside (skipped twice: :data:`SET_ASIDE`) after the others, with their numbers: the
    person put them aside, so the step shown leads the list, and they are never dropped as if ruled out."""
    return [kv for kv in shown if marks.get(kv[0]) != SET_ASIDE] + [kv for kv in shown if marks.get(kv[0]) == SET_ASIDE]


def model_words(obj: ObjectModel, task: Task | str, hcm: CausalModel, attribute: Attribute) -> str:
    """Why the causal model points at ``attribute``, in words made from the object file:
    ``the Cord supplies electricity; a fault there explains "no light is being produced"``."""
    task = Task(task)
    what = [f"the {part_words(p)} {verb_phrase(obj.part_functions.get(p, ''))}".rstrip() for p in attribute.parts]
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


def verb_phrase(function: str) -> str:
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
