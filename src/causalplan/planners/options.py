"""The planners' declared options: one :class:`~causalplan.options.Options` model per planner.

Every way of setting a planner option — ``make_planner("greedy", alpha=0.8)``, the CLI flags
(``--alpha``, ``--beta``, ``--prior``, ``--llm``…) and ``-o key=value``, experiment-config
``options:`` — is checked here, and nowhere else. An option shared by several planners (α, β,
the tie-break, the prior) is declared once, in a mixin below.

Light on purpose: pydantic and the backend registry only (no numba, llama-cpp or openai), so
validating a config constructs no planner, loads no model and opens no cache.

A note on field order: pydantic lists the fields of mixin bases in reverse base order, so
``class GreedyOptions(TieBreakOption, AlphaOption, PriorOption)`` lists prior, alpha, tie_break.
"""

from __future__ import annotations

import os
from typing import Any, Literal

from pydantic import ConfigDict, Field, ValidationInfo, field_validator, model_validator

from causalplan.errors import ConfigError
from causalplan.limits import MAX_SIMULATIONS
from causalplan.llm.backends.registry import DEFAULT_SPEC, backend_options, match_spec, spec_forms
from causalplan.llm.generation import GenerationOptions
from causalplan.llm.parsing import REASONING_MAX_CHARS
from causalplan.llm.wrappers import DEFAULT_STEP_TIMEOUT_S
from causalplan.options import ALLOWED, OPERATIONAL, Options
from causalplan.pomdp.belief import DEFAULT_ALPHA, Prior, TieBreak

#: β when it is not taken from logprobs (paper §4.2, o3-mini/o4-mini).
DEFAULT_BETA = 0.7
#: β = the mean token probability of the answer (paper §4.2, GPT-4o).
LOGPROBS = "logprobs"
#: POMCP simulations per real step (Basu et al. 2025).
DEFAULT_SIMULATIONS = 16384

#: How one of a step's k answers is chosen (planner option ``selection``).
Selection = Literal["first", "vote", "hcm", "logprob", "product"]


# ----- options shared by several planners -----------------------------------------------------
class AlphaOption(Options):
    alpha: float = Field(
        DEFAULT_ALPHA, ge=0.0, le=1.0, description="α: prior belief in an attribute of the causal model (1 − α elsewhere)."
    )


class BetaOption(Options):
    beta: float | Literal["logprobs"] = Field(
        DEFAULT_BETA,
        description="β: the LLM's confidence in its suggestion, or 'logprobs' (mean token probability of the answer).",
        json_schema_extra={ALLOWED: "a number between 0 and 1 or 'logprobs'"},
    )

    @field_validator("beta", mode="before")
    @classmethod
    def _beta(cls, v: Any) -> Any:
        if v == LOGPROBS:
            return v
        if isinstance(v, bool) or not isinstance(v, int | float | str):
            raise ValueError("must be a number between 0 and 1 or 'logprobs'")
        try:
            x = float(v)
        except (ValueError, OverflowError):
            raise ValueError("must be a number between 0 and 1 or 'logprobs'") from None
        if not 0.0 <= x <= 1.0:  # also rejects nan
            raise ValueError("must be a number between 0 and 1 or 'logprobs'")
        return x


class TieBreakOption(Options):
    tie_break: TieBreak = Field("random", description="Greedy ties: random (seeded), first or last in attribute order.")


class PriorOption(Options):
    prior: Prior = Field("hcm", description="B₀: the causal-model prior (α / 1 − α) or none (0.5 everywhere).")


class EvolveOption(Options):
    evolve: bool = Field(
        False,
        description="Evolving HCM: in a grid, the runs of a cell play in order and each starts from the Beta posterior "
        "of what the earlier ones observed (causalplan.planners.evolve).",
    )
    evolve_weight: float = Field(
        2.0, gt=0.0, description="Evolving HCM: pseudo-counts of the α prior, Beta(wα, w(1 − α)) (w(1 − α), wα off the HCM)."
    )


# ----- the planners ----------------------------------------------------------------------------
class GreedyOptions(EvolveOption, TieBreakOption, AlphaOption, PriorOption):
    """``greedy``: act on the attribute of highest belief."""


class NoOptions(Options):
    """``random`` and ``oracle`` take no options."""


class POMCPOptions(AlphaOption):
    """``pomcp`` / ``pomcp+hcm`` (the prior is the planner's: none / the causal model)."""

    simulations: int = Field(DEFAULT_SIMULATIONS, ge=1, le=MAX_SIMULATIONS, description="Simulations per real step.")
    exploration: float = Field(1.0, ge=0.0, description="UCB1 exploration constant c.")
    transforms: int | None = Field(
        None, ge=0, le=MAX_SIMULATIONS, description="Particle reinvigoration moves per step (none: simulations / 16)."
    )
    transform_attempts: int = Field(1000, ge=1, description="Tries per reinvigoration move.")
    horizon: int = Field(1000, ge=1, description="Search depth limit.")
    expand_count: int = Field(1, ge=1, description="Visits before a node is expanded.")
    start_particles: int | None = Field(
        None, ge=1, le=MAX_SIMULATIONS, description="Root particles at the start (none: simulations)."
    )
    mode: Literal["faithful", "corrected"] = Field(
        "faithful", description="faithful: the authors' C++; corrected: observes presence, checks every observation."
    )
    observation: Literal["auto", "present", "terminal"] = Field(
        "auto", description="The search's observation (auto: the mode's)."
    )
    check: Literal["auto", "successes", "all"] = Field(
        "auto", description="Observations a transform must agree with (auto: the mode's)."
    )


class POMCPHCMOptions(EvolveOption, POMCPOptions):
    """``pomcp+hcm``: POMCP's options and the evolving HCM."""


class LLMSpecOption(Options):
    llm: Any = Field(
        DEFAULT_SPEC,
        description="The LLM backend: a spec string (see `causalplan backends`) or, from Python, a backend object.",
        json_schema_extra={ALLOWED: "an LLM spec (smollm2, PATH.gguf, gguf:PATH, openai:MODEL, scripted:FILE)"},
    )

    @field_validator("llm")
    @classmethod
    def _spec(cls, v: Any) -> Any:
        if isinstance(v, str):
            try:
                match_spec(v)
            except ConfigError as exc:
                raise ValueError(str(exc)) from None
            return v.strip()
        if not hasattr(v, "generate"):
            raise ValueError(f"must be an LLM spec ({', '.join(spec_forms())}) or a backend object")
        return v


class LLMOptions(GenerationOptions, TieBreakOption, AlphaOption, BetaOption, LLMSpecOption):
    """``llm`` and ``llm+hcm``. The LLM backend's own options (``base_url``, ``n_ctx``…; see
    :mod:`causalplan.llm.backends.registry`) are accepted beside these and checked by the backend
    the ``llm`` spec names. ``alpha`` and ``tie_break`` are used by ``llm+hcm`` only (``llm``
    accepts them, so one config can set them for both). ``temperature``, ``constrained`` and
    ``max_tokens`` are declared in :class:`~causalplan.llm.generation.GenerationOptions` (listed
    after ``tie_break``: the leftmost base comes last)."""

    model_config = ConfigDict(extra="allow")

    # not operational: it decides which β a step gets, so it is part of the config hash
    logprobs_fallback: bool = Field(
        False, description="beta logprobs: a step whose answer has no usable logprobs takes beta 0.7 (stored per step "
        "as 'fallback', counted in the report) instead of being a fault (retried, then the run stops).",
    )
    step_timeout_s: float = Field(
        DEFAULT_STEP_TIMEOUT_S, gt=0.0, description="Seconds one step may spend on the LLM, across retries.",
        json_schema_extra={OPERATIONAL: True},
    )
    retries: int = Field(
        5, ge=1, description="Attempts on rate limits, server errors and timeouts.", json_schema_extra={OPERATIONAL: True}
    )
    cache: bool | None = Field(
        None, description="SQLite response cache (none: on, except for scripted backends).",
        json_schema_extra={OPERATIONAL: True},
    )
    cache_path: str | None = Field(
        None, description="The cache file (none: $CAUSALPLAN_CACHE_DIR/llm_cache.sqlite).",
        json_schema_extra={OPERATIONAL: True},
    )
    reasoning_max_chars: int | None = Field(
        REASONING_MAX_CHARS, ge=1, description="Bound on the reasoning string under constrained decoding."
    )
    reasoning: Literal["full", "short", "none"] = Field(
        "full",
        description="The answer's reasoning: full (the paper's), short (a few words, ≤ 40 characters) or none (the action only).",
    )
    # inference-time scaling and the LLM's whole action distribution (off by default)
    samples: int = Field(1, ge=1, le=64, description="k: answers drawn per step (one request where the backend allows it).")
    selection: Selection = Field(
        "first",
        description="Which of the k answers acts: first, vote (most named valid new action), hcm (highest belief B), "
        "logprob (highest mean token probability); product (llm+hcm, policy score: argmax B·p_LLM^tau).",
    )
    mask: Literal["none", "tried"] = Field(
        "none",
        description="tried: the answer may name untried actions only (the answer schema lists them; the prompt too, remotely).",
    )
    policy: Literal["sample", "score"] = Field(
        "sample",
        description="score: p_LLM over every untried action (its text's log-likelihood as the answer) instead of sampling.",
    )
    tau: float = Field(1.0, ge=0.0, description="τ of selection product: act on argmax B(att(a)) · p_LLM(a)^τ.")

    @model_validator(mode="after")
    def _selection_needs(self) -> LLMOptions:
        if self.selection == "product" and self.policy != "score":
            raise ValueError("selection product needs policy score (p_LLM over every action)")
        if self.policy == "score" and self.samples > 1:
            raise ValueError("policy score scores every action once; samples must be 1")
        return self

    @field_validator("cache_path", mode="before")
    @classmethod
    def _path(cls, v: Any) -> Any:
        return os.fspath(v) if isinstance(v, os.PathLike) else v

    @model_validator(mode="after")
    def _backend_options(self, info: ValidationInfo) -> LLMOptions:
        owner = (info.context or {}).get("owner", "LLM planner")
        self.backend_options(owner)
        return self

    def backend_options(self, owner: str = "LLM planner") -> dict[str, Any]:
        """The options given for the backend (validated by the backend's declaration)."""
        extra = dict(self.model_extra or {})
        if not isinstance(self.llm, str):
            if extra:
                names = ", ".join(extra)
                raise ConfigError(f"{owner}: options {names} are neither planner options nor usable with a backend object")
            return {}
        backend_options(self.llm, extra, owner)
        return extra


class HybridOptions(EvolveOption, LLMOptions):
    """``llm+hcm``: the LLM planner's options and the evolving HCM."""

    model_config = ConfigDict(extra="allow")
