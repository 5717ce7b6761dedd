"""The generation options every use of an LLM declares alike: ``temperature``, ``constrained``, ``max_tokens``.

Declared once here, in the LLM layer: the LLM planners' options
(:class:`~causalplan.planners.options.LLMOptions`) take them from :class:`GenerationOptions`, and
an elicitation (:mod:`causalplan.llm.elicit`) checks its settings against the same declaration, so
a bad value is the same one-line :class:`~causalplan.errors.ConfigError` wherever it is given.
"""

from __future__ import annotations

from typing import Any

from pydantic import Field

from causalplan.llm.backends.base import DEFAULT_MAX_TOKENS, DEFAULT_REASONING_MAX_TOKENS, DEFAULT_TEMPERATURE
from causalplan.options import Options


class GenerationOptions(Options):
    """How answers are generated (a mixin of the LLM planners' options; validated alone by an elicitation)."""

    temperature: float | None = Field(
        DEFAULT_TEMPERATURE, ge=0.0, description="Sampling temperature (none: not sent, the backend's default)."
    )
    constrained: bool | None = Field(
        None, description="JSON-schema-constrained answers (none: the backend's default, on for the embedded model)."
    )
    max_tokens: int | None = Field(
        None,
        ge=1,
        description=f"Answer token limit (none: the backend's default, {DEFAULT_MAX_TOKENS:,}; "
        f"{DEFAULT_REASONING_MAX_TOKENS:,} for reasoning models).",
    )


def check_generation_settings(owner: str, **settings: Any) -> None:
    """Check ``temperature``, ``max_tokens`` and ``constrained`` against :class:`GenerationOptions`:
    a bad value is one :class:`~causalplan.errors.ConfigError` line naming ``owner``."""
    GenerationOptions.validated(owner, settings)
