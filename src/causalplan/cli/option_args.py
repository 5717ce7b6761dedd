"""The words of the command lines that set planner and LLM-backend options: ``-o key=value`` and the flags
the LLM backends declare (``--base-url URL``), read the same way by ``run`` and ``experiment run | plan``."""

from __future__ import annotations

from typing import Any

import yaml

from causalplan._yaml import load_yaml_text, yaml_error_message
from causalplan.errors import ConfigError


def parse_options(pairs: list[str]) -> dict[str, Any]:
    """``key=value`` pairs; values are read as YAML scalars (``0.7``, ``true``, ``logprobs``)."""
    out: dict[str, Any] = {}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        if not sep or not key.strip():
            raise ConfigError(f"planner option {pair!r} is not of the form key=value")
        try:
            out[key.strip()] = load_yaml_text(value)
        except yaml.YAMLError as exc:
            raise ConfigError(f"-o {key.strip()}: {value[:60]!r}: {yaml_error_message(exc)}") from None
        except RecursionError:
            raise ConfigError(f"-o {key.strip()}: the value is nested too deeply") from None
    return out


def backend_flag_options(args: list[str]) -> dict[str, Any]:
    """The LLM backends' own flags among the words ``run`` did not know (``--base-url URL`` or
    ``--base-url=URL``: :func:`~causalplan.llm.backends.registry.backend_flags`), as options; any other
    word is a one-line error."""
    from causalplan.llm.backends.registry import backend_flags

    flags = backend_flags()
    out: dict[str, Any] = {}
    words = list(args)
    while words:
        word = words.pop(0)
        flag, eq, value = word.partition("=")
        if flag not in flags:
            known = ", ".join(flags) or "none"
            raise ConfigError(f"No such option: {flag} (the LLM backends' flags: {known}; or -o key=value)")
        if not eq:
            if not words:
                raise ConfigError(f"option {flag} requires a value")
            value = words.pop(0)
        out[flags[flag][0]] = value
    return out


#: The help of ``--data-dir`` (run, assist, serve): where ``--causal-model crowd#K`` and the like are read.
DATA_DIR_HELP = ("Folder of Basu et al.'s causal-model files, for crowd, crowd#K, aggregate… (default "
                 "$CAUSALPLAN_BASU2025_DIR, else what 'causalplan data get' fetched, else ../shared/basu2025).")
PRICE_HELP = ("The price of a model, USD per 1M input, output and (optionally) cached input tokens, e.g. "
              "gpt-4o=2.5,10,1.25 (over the shipped table of `causalplan experiment plan`); repeatable.")
PRICES_FILE_HELP = "A YAML file of prices: {MODEL: {input: IN, output: OUT, cached_input: CACHED}} (USD per 1M tokens)."


def budget_help(name: str) -> str:
    """A budget flag's help, from its declaration (:class:`~causalplan.run_options.BudgetOptions`)."""
    from causalplan.run_options import BudgetOptions

    return str(BudgetOptions.model_fields[name].description)


def budget_of(max_cost: float | None, max_tokens: int | None, max_calls: int | None) -> Any:
    """``--max-cost``, ``--max-tokens``, ``--max-calls`` as checked :class:`~causalplan.run_options.BudgetOptions`
    (a negative value: one line naming the flag)."""
    from causalplan.run_options import BudgetOptions

    values = {"max_cost": max_cost, "max_tokens": max_tokens, "max_calls": max_calls}
    for name, value in values.items():
        if value is not None and value < 0:
            raise ConfigError(f"--{name.replace('_', '-')} {value:g}: must be ≥ 0")
    return BudgetOptions.validated("budget", values)
