"""Jump-forward constrained decoding: the tokens an answer schema forces, found without the model.

The planner's answer schema (:func:`causalplan.llm.parsing.answer_schema`) fixes key order, and
here also whitespace: an answer is the canonical JSON text ``json.dumps`` writes —

    {"reasoning": "<free text>", "next_step": {"action": "Replace", "parts": ["Bulb"]}}

— so it is one of finitely many *head* strings (``{"reasoning": "``), a free JSON string's content,
and one of finitely many *tail* strings (``", "next_step": {…}}``, one per action); with
``reasoning: none`` the whole answer is one of finitely many strings (verbs × parts).
:func:`plan_for` compiles a schema to that :class:`AnswerPlan` (None for a schema of another shape:
the backend then decodes as before) and to a llama.cpp grammar (GBNF) of exactly that language.

Decoding with a plan (:class:`PlanState`): the finite strings are tokenized canonically and put in
a **token trie** (as :mod:`._score` scores candidates); a node with one child is a forced token —
every remaining candidate continues with it — and is appended without sampling; at a node with
several children the model chooses among those tokens only (greedy, or the sampler chain over
them). Only the free string is sampled against the grammar. The decoder
(:class:`~._decode.AnswerDecoder`) evaluates a chosen token and the forced span after it in one
forward pass, as a prompt chunk is read, and the answer ends when its trie does: no pass is spent
on the closing braces or on the end-of-text token.
"""

from __future__ import annotations

import itertools
import json
import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

#: More finite strings than this and a schema is not planned (decoded as before).
MAX_STRINGS = 20_000

#: The grammar of one character of a JSON string: as llama-cpp-python's ``from_json_schema``
#: writes it, so the free text allows what today's grammar allows.
_CHAR = r'[^"\\] | "\\" (["\\/bfnrt] | "u" [0-9a-fA-F] [0-9a-fA-F] [0-9a-fA-F] [0-9a-fA-F])'


def _finite(schema: Any) -> list[Any] | None:
    """Every value ``schema`` allows, in schema order, if they are finitely many and this module
    knows the construct (``const``, ``enum``, ``anyOf``, arrays of fixed length bounds, objects whose
    properties are all required); else None."""
    if not isinstance(schema, dict):
        return None
    if "const" in schema:
        return [schema["const"]]
    if "enum" in schema:
        return list(schema["enum"])
    if "anyOf" in schema or "oneOf" in schema:
        values: list[Any] = []
        for option in schema.get("anyOf") or schema.get("oneOf") or []:
            sub = _finite(option)
            if sub is None:
                return None
            values += [v for v in sub if v not in values]
        return values
    kind = schema.get("type")
    if kind == "array":
        items = _finite(schema.get("items"))
        lo, hi = int(schema.get("minItems", 0)), schema.get("maxItems")
        if items is None or hi is None or int(hi) - lo > 4:
            return None
        out: list[Any] = []
        for n in range(lo, int(hi) + 1):
            if len(items) ** n > MAX_STRINGS:
                return None
            out += [list(p) for p in itertools.product(items, repeat=n)]
        return out
    if kind == "object":
        props = _properties(schema)
        if props is None:
            return None
        per: list[list[Any]] = []
        for _, sub in props:
            vals = _finite(sub)
            if vals is None:
                return None
            per.append(vals)
        total = 1
        for vals in per:
            total *= len(vals)
        if total > MAX_STRINGS:
            return None
        return [dict(zip((k for k, _ in props), combo, strict=True)) for combo in itertools.product(*per)]
    return None


def _properties(schema: dict[str, Any]) -> list[tuple[str, Any]] | None:
    """An object's properties in order, if all are required and nothing else is allowed."""
    props = schema.get("properties")
    if not isinstance(props, dict) or not props:
        return None
    if set(schema.get("required") or []) != set(props) or schema.get("additionalProperties") not in (None, False):
        return None
    return list(props.items())


def _free_string(schema: Any) -> tuple[int | None] | None:
    """``(maxLength,)`` if ``schema`` is a plain string (free text), else None."""
    if not isinstance(schema, dict) or schema.get("type") != "string":
        return None
    if set(schema) - {"type", "maxLength", "description", "title"}:
        return None
    hi = schema.get("maxLength")
    return (None if hi is None else int(hi),)


def _dumps(value: Any) -> str:
    return json.dumps(value)  # the canonical text: ", " and ": " separators, ASCII


def _gbnf_literal(text: str) -> str:
    out = ['"']
    for ch in text:
        if ch in '"\\':
            out.append("\\" + ch)
        elif ch == "\n":
            out.append("\\n")
        elif ch == "\r":
            out.append("\\r")
        elif ch == "\t":
            out.append("\\t")
        elif ord(ch) < 0x20:
            out.append(f"\\x{ord(ch):02X}")
        else:
            out.append(ch)
    out.append('"')
    return "".join(out)


@dataclass(eq=False)
class AnswerPlan:
    """The language of a schema's answers: ``heads`` (``free`` None: the whole answers), then a free
    string's content of at most ``free_max`` characters, then one of ``tails`` (its closing quote
    first). ``gbnf`` is the llama.cpp grammar of exactly these texts."""

    heads: tuple[bytes, ...]
    free: bool
    free_max: int | None
    tails: tuple[bytes, ...]
    gbnf: str
    _tries: dict[tuple[int, str, bytes], Trie] = field(default_factory=dict, repr=False)
    _lock: threading.Lock = field(default_factory=threading.Lock, repr=False)

    def trie(self, which: str, rest: bytes, vocab_key: int, tokenize: Callable[[bytes], list[int]]) -> Trie:
        """The token trie of the ``heads`` or of the ``tails`` that start with ``rest`` (their remainders
        after it), tokenized canonically by ``tokenize`` (memoised per vocabulary and ``rest``)."""
        key = (vocab_key, which, rest)
        with self._lock:
            trie = self._tries.get(key)
        if trie is None:
            pool = self.heads if which == "head" else self.tails
            trie = Trie([tokenize(s[len(rest) :]) for s in pool if s.startswith(rest) and len(s) > len(rest)])
            with self._lock:
                self._tries[key] = trie
        return trie


class Trie:
    """Token sequences as a trie: ``children[node]`` maps a token to the next node; node 0 is the root."""

    def __init__(self, sequences: Sequence[Sequence[int]]):
        self.children: list[dict[int, int]] = [{}]
        self.terminal: list[bool] = [False]
        for seq in sequences:
            at = 0
            for tok in seq:
                nxt = self.children[at].get(int(tok))
                if nxt is None:
                    nxt = self.children[at][int(tok)] = len(self.children)
                    self.children.append({})
                    self.terminal.append(False)
                at = nxt
            self.terminal[at] = True
        self.size = len(sequences)


def plan_for(schema: dict[str, Any] | None) -> AnswerPlan | None:
    """The :class:`AnswerPlan` of ``schema`` (memoised by its JSON text), or None when its shape is not
    one this module plans: an object of required properties in order, each finitely many values or
    (at most one of them) a plain string."""
    if schema is None:
        return None
    text = json.dumps(schema, sort_keys=False)
    with _PLANS_LOCK:
        if text in _PLANS:
            return _PLANS[text]
    plan = _compile(schema)
    with _PLANS_LOCK:
        _PLANS[text] = plan
    return plan


_PLANS: dict[str, AnswerPlan | None] = {}
_PLANS_LOCK = threading.Lock()


def _compile(schema: dict[str, Any]) -> AnswerPlan | None:
    if schema.get("type") != "object":
        return None
    props = _properties(schema)
    if props is None:
        return None
    free_at = [i for i, (_, sub) in enumerate(props) if _finite(sub) is None]
    if len(free_at) > 1 or (free_at and _free_string(props[free_at[0]][1]) is None):
        return None
    if not free_at:
        values = _finite(schema)
        if values is None or not values:
            return None
        answers = tuple(_dumps(v).encode() for v in values)
        gbnf = "root ::= " + " | ".join(_gbnf_literal(a.decode()) for a in answers) + "\n"
        return AnswerPlan(heads=answers, free=False, free_max=None, tails=(), gbnf=gbnf)
    i = free_at[0]
    (free_max,) = _free_string(props[i][1]) or (None,)

    def texts(part: list[tuple[str, Any]]) -> list[str] | None:
        per = []
        for key, sub in part:
            vals = _finite(sub)
            if vals is None:
                return None
            per.append([f"{_dumps(key)}: {_dumps(v)}" for v in vals])
        total = 1
        for p in per:
            total *= len(p)
        if total > MAX_STRINGS:
            return None
        return [", ".join(combo) for combo in itertools.product(*per)]

    before, after = texts(props[:i]), texts(props[i + 1 :])
    if before is None or after is None:
        return None
    key = _dumps(props[i][0])
    heads = tuple(("{" + (b + ", " if b else "") + key + ': "').encode() for b in before)
    tails = tuple(('"' + (", " + a if a else "") + "}").encode() for a in after)
    rep = "char*" if free_max is None else f"char{{0,{free_max}}}"
    gbnf = (
        "root ::= head free tail\n"
        "head ::= " + " | ".join(_gbnf_literal(h.decode()) for h in heads) + "\n"
        f"free ::= {rep}\n"
        f"char ::= {_CHAR}\n"
        "tail ::= " + " | ".join(_gbnf_literal(t.decode()) for t in tails) + "\n"
    )
    return AnswerPlan(heads=heads, free=True, free_max=free_max, tails=tails, gbnf=gbnf)


class PlanState:
    """Where one answer is in its :class:`AnswerPlan`: in the finite head (or the whole finite answer),
    in the free string, in the finite tail, or done.

    :meth:`forced` gives the tokens forced from here (every remaining candidate continues with them);
    :meth:`choices` the tokens the model chooses among at a trie node (None in the free string, where
    the grammar decides); :meth:`push` records a chosen or sampled token with its text.
    """

    def __init__(self, plan: AnswerPlan, vocab_key: int, tokenize: Callable[[bytes], list[int]]):
        self.plan = plan
        self._key = vocab_key
        self._tokenize = tokenize
        self.phase = "head"
        self.trie: Trie | None = plan.trie("head", b"", vocab_key, tokenize)
        self.node = 0
        self._escape = False  # in the free string: the last byte was an unescaped backslash
        self.forced_count = 0  # tokens appended without the model's choice

    @property
    def done(self) -> bool:
        return self.phase == "done"

    @property
    def in_grammar(self) -> bool:
        """Whether the grammar still follows the answer (it does up to the end of the free string)."""
        return self.plan.free and self.phase in ("head", "free")

    def choices(self) -> list[int] | None:
        if self.trie is None:
            return None
        return list(self.trie.children[self.node])

    def forced(self) -> list[int]:
        """Take the tokens forced from here (possibly none), advancing past them."""
        out: list[int] = []
        while self.trie is not None and not self.done:
            kids = self.trie.children[self.node]
            if len(kids) != 1 or self.trie.terminal[self.node]:
                break
            tok = next(iter(kids))
            out.append(tok)
            self._walk(tok)
        self.forced_count += len(out)
        return out

    def push(self, token: int, piece: bytes) -> None:
        """Advance past ``token`` (chosen among :meth:`choices`, or sampled in the free string)."""
        if self.trie is not None:
            if token not in self.trie.children[self.node]:
                raise ValueError(f"token {token} is not a continuation of the answer plan")
            self._walk(token)
            return
        # the free string: find its closing quote (an unescaped ")
        for i, byte in enumerate(piece):
            if self._escape:
                self._escape = False
            elif byte == 0x5C:  # backslash
                self._escape = True
            elif byte == 0x22:  # the closing quote: the tail begins here
                rest = piece[i:]
                if not any(t.startswith(rest) for t in self.plan.tails):
                    raise ValueError(f"{rest!r} does not begin any ending of the answer plan")
                if rest in self.plan.tails:  # the token held the whole tail
                    self.phase, self.trie = "done", None
                    return
                self.phase = "tail"
                self.trie = self.plan.trie("tail", rest, self._key, self._tokenize)
                self.node = 0
                return

    def _walk(self, token: int) -> None:
        assert self.trie is not None
        self.node = self.trie.children[self.node][token]
        if not self.trie.children[self.node]:  # a leaf: this part of the answer is complete
            if self.phase == "head" and self.plan.free:
                self.phase, self.trie, self.node = "free", None, 0
            else:
                self.phase, self.trie = "done", None
