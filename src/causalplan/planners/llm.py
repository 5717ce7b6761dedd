"""The LLM planner ``llm`` (paper §3.2, DESIGN §5): the LLM is the policy.

Each step the LLM gets the prompt of Figure 1 / Fig. 8 (:mod:`causalplan.llm.prompts`) and
returns one action, which is executed as is. A repeat, a part not in the object, the wrong
number of parts, the wrong verb or an answer that cannot be parsed is a wasted step
(the environment scores it; the history shows the action as the LLM named it, failed).

Decision log (``Decision.info``, JSON-serializable)::

    {"llm": {"raw", "parsed_action", "named", "status", "prompt_tokens", "completion_tokens",
             "cached_prompt_tokens", "latency_s", "cache_hit", "beta", "beta_source",
             "sample_index"},
     "final_action": "Replace(Cord)"}

The machinery shared with ``llm+hcm`` (options, backend stack, asking the LLM) is here too.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from causalplan.errors import ConfigError, check_choice
from causalplan.llm.backends.base import GenerationSettings, LLMBackend, LLMRequest, LLMResponse
from causalplan.llm.parsing import REASONING_MAX_CHARS, ParsedAnswer, answer_schema, parse_answer
from causalplan.llm.prompts import HistoryEntry, build_messages
from causalplan.llm.resolve import DEFAULT_SPEC, resolve_backend, spec_of, wrap_backend
from causalplan.objects.attribute import Attribute
from causalplan.planners.base import Decision
from causalplan.pomdp.actions import Action
from causalplan.pomdp.belief import DEFAULT_ALPHA, TIE_BREAKERS
from causalplan.pomdp.problem import Problem, StepOutcome
from causalplan.pomdp.reward import StepKind
from causalplan.pomdp.trajectory import Step

log = logging.getLogger("causalplan.llm")

#: β when it is not taken from logprobs (paper §4.2, o3-mini/o4-mini).
DEFAULT_BETA = 0.7
LOGPROBS = "logprobs"


@dataclass(frozen=True)
class LLMAnswer:
    """One LLM call of a step: the response, the parsed answer, β from it."""

    response: LLMResponse
    parsed: ParsedAnswer
    beta: float
    beta_source: str  # fixed | logprobs | fallback
    sample_index: int

    def log(self) -> dict[str, Any]:
        r = self.response
        return {
            "raw": r.text,
            "parsed_action": str(self.parsed.action),
            "named": self.parsed.named,
            "status": self.parsed.status,
            "prompt_tokens": r.prompt_tokens,
            "completion_tokens": r.completion_tokens,
            "cached_prompt_tokens": r.cached_prompt_tokens,
            "latency_s": r.latency_s,
            "cache_hit": r.cache_hit,
            "beta": self.beta,
            "beta_source": self.beta_source,
            "mean_token_probability": r.mean_token_probability,
            "response_format": r.response_format,
            "sample_index": self.sample_index,
        }


class LLMPlannerBase:
    """Options shared by ``llm`` and ``llm+hcm``.

    llm            backend spec (``smollm2``, ``PATH.gguf``, ``openai:MODEL``, ``scripted:FILE``)
                   or a backend object
    beta           β: a float in [0, 1] or ``"logprobs"`` (mean token probability of the answer)
    alpha          α of the HCM prior (used by ``llm+hcm``)
    temperature    sampling temperature (None: the backend's default / not sent)
    constrained    JSON-schema-constrained answers; None = the backend's default (on for the
                   embedded model, off for OpenAI-compatible and scripted backends)
    tie_break      greedy tie-breaking: ``random`` (seeded), ``first`` or ``last``
    cache          SQLite response cache; None = on, except for scripted backends
    cache_path     the cache file (default ``~/.cache/causalplan/llm_cache.sqlite``)
    max_tokens     answer token limit (None: backend default; 160 for the embedded model)
    reasoning_max_chars  bound on the reasoning string under constrained decoding
    base_url, reasoning_effort, timeout_s   OpenAI-compatible options
    n_ctx, n_threads                         embedded options
    retries        attempts on rate limits / server errors
    """

    name = "llm"

    def __init__(
        self,
        llm: str | LLMBackend = DEFAULT_SPEC,
        *,
        beta: float | str = DEFAULT_BETA,
        alpha: float = DEFAULT_ALPHA,
        temperature: float | None = 0.7,
        constrained: bool | None = None,
        tie_break: str = "random",
        cache: bool | None = None,
        cache_path: str | Path | None = None,
        max_tokens: int | None = None,
        reasoning_max_chars: int | None = REASONING_MAX_CHARS,
        base_url: str | None = None,
        reasoning_effort: str | None = None,
        timeout_s: float | None = None,
        n_ctx: int | None = None,
        n_threads: int | None = None,
        retries: int = 5,
        name: str | None = None,
    ):
        if isinstance(beta, str):
            if beta != LOGPROBS:
                try:
                    beta = float(beta)
                except ValueError:
                    raise ConfigError(f"beta must be a number in [0, 1] or 'logprobs', got {beta!r}") from None
        if isinstance(beta, int | float) and not 0.0 <= float(beta) <= 1.0:
            raise ConfigError(f"beta must be in [0, 1], got {beta}")
        if not 0.0 <= alpha <= 1.0:
            raise ConfigError(f"alpha must be in [0, 1], got {alpha}")
        check_choice("tie_break", tie_break, TIE_BREAKERS)
        self.beta: float | str = beta if beta == LOGPROBS else float(beta)
        self.alpha = float(alpha)
        self.temperature = temperature
        self.tie_break = tie_break
        self.max_tokens = max_tokens
        self.reasoning_max_chars = reasoning_max_chars
        self.base_url = base_url
        self.reasoning_effort = reasoning_effort
        self.cache_path = str(cache_path) if cache_path is not None else None
        if name is not None:
            self.name = name
        raw = resolve_backend(
            llm,
            base_url=base_url,
            reasoning_effort=reasoning_effort,
            timeout_s=timeout_s,
            n_ctx=n_ctx,
            n_threads=n_threads,
        )
        self.llm_spec = llm if isinstance(llm, str) else spec_of(raw)
        self.constrained = bool(getattr(raw, "default_constrained", False)) if constrained is None else constrained
        self.cache = (getattr(raw, "name", "") != "scripted") if cache is None else bool(cache)
        self.backend: LLMBackend = wrap_backend(raw, cache=self.cache, cache_path=cache_path, retries=retries)

    def settings(self) -> dict[str, Any]:
        return {
            "llm": self.llm_spec,
            "backend": str(getattr(self.backend, "name", "")),
            "model": str(getattr(self.backend, "model", "")),
            "beta": self.beta,
            "alpha": self.alpha,
            "temperature": self.temperature,
            "constrained": self.constrained,
            "tie_break": self.tie_break,
            "cache": self.cache,
            "cache_path": self.cache_path,
            "max_tokens": self.max_tokens,
            "reasoning_max_chars": self.reasoning_max_chars if self.constrained else None,
            "base_url": self.base_url,
            "reasoning_effort": self.reasoning_effort,
        }


class LLMPolicyBase:
    """Asks the LLM for the next action; keeps the prompt history and the tried attributes."""

    def __init__(self, planner: LLMPlannerBase, problem: Problem, rng: np.random.Generator):
        self.planner = planner
        self.problem = problem
        self.rng = rng
        # The sample index comes from the episode's rng: another seed → another sample of
        # every prompt; the same seed → the same cache keys, so a rerun replays the cache.
        self.sample_index = int(rng.integers(2**31 - 1))
        self.history: list[HistoryEntry] = []
        self.tried: set[Attribute] = set()
        self.schema = answer_schema(problem, planner.reasoning_max_chars) if planner.constrained else None
        self._warned_beta = False

    def ask(self) -> LLMAnswer:
        p = self.planner
        want_logprobs = p.beta == LOGPROBS
        settings = GenerationSettings(
            temperature=p.temperature,
            max_tokens=p.max_tokens,
            logprobs=want_logprobs,
            response_schema=self.schema,
            reasoning_effort=p.reasoning_effort,
            seed=(self.sample_index + len(self.history)) % (2**31 - 1),
        )
        request = LLMRequest(
            messages=build_messages(self.problem.object, self.problem.task, self.history),
            settings=settings,
            sample_index=self.sample_index,
        )
        response = p.backend.generate(request)
        parsed = parse_answer(response.text, self.problem, self.tried)
        if not want_logprobs:
            beta, source = float(p.beta), "fixed"
        elif response.mean_token_probability is not None:
            beta, source = response.mean_token_probability, LOGPROBS
        else:
            if not self._warned_beta:
                log.warning("beta='logprobs' but the backend returned no logprobs; using beta=%s", DEFAULT_BETA)
                self._warned_beta = True
            beta, source = DEFAULT_BETA, "fallback"
        return LLMAnswer(response, parsed, beta, source, self.sample_index)

    def record(self, action_text: str, action: Action | None, outcome: StepOutcome) -> None:
        self.history.append(HistoryEntry(action_text, outcome.observation))
        if action is not None and outcome.kind == StepKind.NEW:
            self.tried.add(action.attribute)


class LLMPolicy(LLMPolicyBase):
    def decide(self, history: Sequence[Step]) -> Decision:
        answer = self.ask()
        action = answer.parsed.action
        info = {"llm": answer.log(), "final_action": str(action)}
        return Decision(action, info)

    def observe(self, decision: Decision, outcome: StepOutcome) -> None:
        action = decision.action if isinstance(decision.action, Action) else None
        text = str(action) if action is not None else _invalid_text(decision)
        self.record(text, action, outcome)


def _invalid_text(decision: Decision) -> str:
    """How the history shows an invalid answer: the action as named, else a placeholder."""
    llm = decision.info.get("llm")
    named = llm.get("named") if isinstance(llm, dict) else None
    if isinstance(named, str) and named:
        return named
    reason = getattr(decision.action, "reason", "invalid")
    return f"(no valid action: {reason})"


class LLMPlanner(LLMPlannerBase):
    """``llm``: the LLM's action, executed as is (paper §3.2)."""

    name = "llm"

    def start(self, problem: Problem, rng: np.random.Generator) -> LLMPolicy:
        return LLMPolicy(self, problem, rng)

    def settings(self) -> dict[str, Any]:
        s = super().settings()
        s.pop("alpha")
        s.pop("tie_break")
        return s
