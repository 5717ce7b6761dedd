"""What paid LLM APIs charge, for the plan's cost estimate, the spend shown while a run plays and ``--max-cost``.

A :class:`Price` is USD per million tokens: prompt tokens the provider evaluated (``input``), prompt tokens
its prompt cache served (``cached_input``, billed lower; the same as ``input`` where the provider has no such
discount) and completion tokens (``output``; a reasoning model's hidden reasoning tokens are completion
tokens and billed as such, OpenAI and DeepSeek alike). The cost of one answered request is

    cost = ((prompt − cached) · input + cached · cached_input + completion · output) / 10⁶

:data:`SHIPPED` holds the list prices of the models the paper and its neighbours use, as published on the
providers' pricing pages on :data:`PRICES_DATE`; prices change, so every figure printed with them says the
date, and ``--price MODEL=IN,OUT[,CACHED]`` (:func:`parse_price`) or a prices file (:func:`read_prices_file`)
overrides them. A model is looked up by its name as the backend sends it (:meth:`PriceTable.lookup`):
case-insensitive, a provider prefix (``openai/``, ``deepseek/``) dropped, and a dated snapshot
(``gpt-4o-2024-08-06``) priced as its model; ``gpt-4o-mini`` is not ``gpt-4o``. The embedded model costs
nothing (:data:`FREE_BACKENDS`).
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from causalplan.errors import ConfigError

#: When the shipped prices were read off the providers' pricing pages.
PRICES_DATE = "2025-08-01"

#: Backends whose answers cost no money (a model run on this machine).
FREE_BACKENDS = frozenset({"embedded", "scripted"})


@dataclass(frozen=True)
class Price:
    """USD per million tokens (see the module docstring). ``cached_input`` None: as ``input``."""

    input: float
    output: float
    cached_input: float | None = None
    source: str = ""

    def cost(self, prompt_tokens: int, completion_tokens: int, cached_prompt_tokens: int | None = 0) -> float:
        """USD for one request with these token counts (cached ≤ prompt)."""
        cached = min(max(int(cached_prompt_tokens or 0), 0), max(prompt_tokens, 0))
        cached_rate = self.input if self.cached_input is None else self.cached_input
        return ((max(prompt_tokens, 0) - cached) * self.input + cached * cached_rate
                + max(completion_tokens, 0) * self.output) / 1e6

    def text(self) -> str:
        """``$2.50 in, $1.25 cached, $10.00 out per 1M tokens``."""
        cached = "" if self.cached_input is None else f", ${self.cached_input:g} cached"
        return f"${self.input:g} in{cached}, ${self.output:g} out per 1M tokens"


_OPENAI = "https://openai.com/api/pricing"
_DEEPSEEK = "https://api-docs.deepseek.com/quick_start/pricing"
_GOOGLE = "https://ai.google.dev/gemini-api/docs/pricing"

#: List prices on :data:`PRICES_DATE` (USD per 1M tokens). DeepSeek's are its standard (not off-peak)
#: prices for a cache miss (input) and a cache hit (cached input); Gemini 2.5 Pro's those of prompts up to
#: 200,000 tokens (every prompt here is far shorter).
SHIPPED: dict[str, Price] = {
    "gpt-4o": Price(2.50, 10.00, 1.25, _OPENAI),
    "gpt-4o-mini": Price(0.15, 0.60, 0.075, _OPENAI),
    "o1": Price(15.00, 60.00, 7.50, _OPENAI),
    "o3-mini": Price(1.10, 4.40, 0.55, _OPENAI),
    "o4-mini": Price(1.10, 4.40, 0.275, _OPENAI),
    "deepseek-r1": Price(0.55, 2.19, 0.14, _DEEPSEEK),
    "deepseek-chat": Price(0.27, 1.10, 0.07, _DEEPSEEK),
    "gemini-2.5-pro": Price(1.25, 10.00, 0.31, _GOOGLE),
}

#: Other names providers give the same models.
ALIASES: dict[str, str] = {
    "deepseek-reasoner": "deepseek-r1",
    "deepseek-v3": "deepseek-chat",
    "chatgpt-4o-latest": "gpt-4o",
}

#: A dated snapshot or release tag after a model's name: ``-2024-08-06``, ``-20240806``, ``-latest``, ``-0125``.
_SNAPSHOT = re.compile(r"-(\d{4}-\d{2}-\d{2}|\d{8}|\d{4}|latest|preview(-\d{2}-\d{2})?)$")


def normalise_model(model: str) -> str:
    """The name a model is priced under: lower case, no provider prefix (``openai/gpt-4o`` → ``gpt-4o``)."""
    return model.strip().lower().rsplit("/", 1)[-1]


@dataclass(frozen=True)
class PriceTable:
    """Prices by model name (:data:`SHIPPED` overridden by the user's); ``date``: when the shipped ones were read."""

    prices: Mapping[str, Price] = field(default_factory=lambda: dict(SHIPPED))
    date: str = PRICES_DATE
    overridden: frozenset[str] = frozenset()  # the names the user priced (their prices are the user's, not dated)

    def lookup(self, model: str) -> Price | None:
        """The price of ``model`` (see the module docstring), or None when the table does not know it."""
        name = normalise_model(model)
        for candidate in _candidates(name):
            found = self.prices.get(candidate)
            if found is not None:
                return found
        return None

    def priced_as(self, model: str) -> str | None:
        """The table's name for ``model`` (``gpt-4o`` for ``gpt-4o-2024-08-06``), or None."""
        name = normalise_model(model)
        return next((c for c in _candidates(name) if c in self.prices), None)

    def with_prices(self, extra: Mapping[str, Price]) -> PriceTable:
        """This table with ``extra`` added or replacing entries (``--price``, a prices file)."""
        names = {normalise_model(k): v for k, v in extra.items()}
        return replace(self, prices={**self.prices, **names}, overridden=self.overridden | frozenset(names))

    def source_of(self, model: str) -> str:
        """Where ``model``'s price comes from: ``given`` (the user's) or ``list price on DATE``."""
        name = self.priced_as(model)
        if name is None:
            return "no price"
        return "given" if name in self.overridden else f"list price on {self.date}"

    def to_json(self) -> dict[str, Any]:
        return {"date": self.date, "prices": {k: {"input": p.input, "cached_input": p.cached_input, "output": p.output}
                                             for k, p in sorted(self.prices.items())}}


def _candidates(name: str) -> list[str]:
    out = [name, ALIASES.get(name, "")]
    stripped = _SNAPSHOT.sub("", name)
    if stripped != name:
        out += [stripped, ALIASES.get(stripped, "")]
    return [c for c in out if c]


def no_price_hint(model: str) -> str:
    """What to tell a user whose model has no price: ``no price for MODEL (give --price MODEL=IN,OUT)``."""
    return f"no price for {model} (give --price {model}=IN,OUT: USD per 1M input and output tokens)"


def _number(text: str, what: str, where: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise ConfigError(f"{where}: {what} {text.strip()!r} is not a number (USD per 1M tokens)") from None
    if not math.isfinite(value) or value < 0:
        raise ConfigError(f"{where}: {what} {text.strip()!r} must be a number ≥ 0 (USD per 1M tokens)")
    return value


def parse_price(text: str, where: str = "--price") -> tuple[str, Price]:
    """``MODEL=IN,OUT[,CACHED]`` (USD per 1M input, output and cached input tokens) as (model, price)."""
    model, sep, values = text.partition("=")
    model = model.strip()
    parts = [p for p in values.split(",")]
    if not sep or not model or len(parts) not in (2, 3) or not all(p.strip() for p in parts):
        raise ConfigError(f"{where} {text[:80]!r}: give MODEL=IN,OUT or MODEL=IN,OUT,CACHED "
                          "(USD per 1M input, output and cached input tokens, e.g. gpt-4o=2.5,10,1.25)")
    where = f"{where} {model}"
    numbers = [_number(p, what, where) for p, what in zip(parts, ("input", "output", "cached input"), strict=False)]
    return model, Price(numbers[0], numbers[1], numbers[2] if len(numbers) == 3 else None, "given")


def read_prices_file(path: str | Path) -> dict[str, Price]:
    """A prices file: YAML or JSON ``{MODEL: {input: IN, output: OUT, cached_input: CACHED}}`` (USD per 1M tokens)."""
    from causalplan._yaml import read_yaml_mapping

    raw = read_yaml_mapping(Path(path), ConfigError, "MODEL: {input, output, cached_input}")
    out: dict[str, Price] = {}
    for model, entry in raw.items():
        where = f"{path}: {model}"
        if not isinstance(entry, dict) or not {"input", "output"} <= set(entry) or set(entry) - {"input", "output",
                                                                                               "cached_input"}:
            raise ConfigError(f"{where}: give input, output and optionally cached_input (USD per 1M tokens)")
        values = {k: _number(str(v), k.replace("_", " "), where) for k, v in entry.items() if v is not None}
        out[str(model)] = Price(values["input"], values["output"], values.get("cached_input"), "given")
    return out


def price_table(prices: list[str] | None = None, prices_file: str | Path | None = None) -> PriceTable:
    """The shipped table with a prices file and ``--price`` values on top (the flags win)."""
    table = PriceTable()
    if prices_file is not None:
        table = table.with_prices(read_prices_file(prices_file))
    if prices:
        table = table.with_prices(dict(parse_price(p) for p in prices))
    return table


def usd(amount: float) -> str:
    """An amount as the command lines show it: ``$12.35``, ``$0.0042`` below a cent (``$0.00`` for nothing)."""
    if 0 < abs(amount) < 0.01:
        return f"${amount:.4f}"
    return f"${amount:,.2f}"


def cost_of(table: PriceTable, backend: str, model: str, prompt_tokens: int, completion_tokens: int,
            cached_prompt_tokens: int | None = 0) -> float | None:
    """USD of one request to ``backend``/``model`` (0 for a free backend; None: no price known)."""
    if backend in FREE_BACKENDS:
        return 0.0
    price = table.lookup(model)
    return None if price is None else price.cost(prompt_tokens, completion_tokens, cached_prompt_tokens)
