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
