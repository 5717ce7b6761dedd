"""Several answers to one prompt (planner option ``samples: k``, issue 11 §2).

The k requests of a step differ only in their sample index (and the seed derived from it), so
each sample has its own response-cache entry. :func:`generate_many` hands them to a backend's
``generate_many(requests)`` when it has one — the wrappers pass it on (the cache asks only for
the samples it does not hold), the OpenAI-compatible backend sends one request with ``n = k``,
the embedded model decodes them as batched sequences sharing the prompt's KV cache (``batch:
true``; without it, in turn) — and otherwise asks for them one after the other (the fallback:
k calls, each with its own sample index).

Scoring (``policy: score``): a backend with ``score_candidates(messages, texts) -> CandidateScores``
(the embedded model) gives the log-likelihood of every candidate action's answer text; p_LLM is
their softmax over the candidates (:func:`softmax`).
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass

from .backends.base import LLMBackend, LLMRequest, LLMResponse


def generate_many(backend: LLMBackend, requests: Sequence[LLMRequest]) -> list[LLMResponse]:
    """The answers to ``requests``, in order: one call to ``backend.generate_many`` if it has it."""
    if not requests:
        return []
    many = getattr(backend, "generate_many", None)
    if len(requests) > 1 and callable(many):
        responses = list(many(list(requests)))
        if len(responses) != len(requests):
            raise ValueError(f"generate_many returned {len(responses)} answers for {len(requests)} requests")
        return responses
    return [backend.generate(r) for r in requests]


def same_prompt(requests: Sequence[LLMRequest]) -> bool:
    """Whether the requests differ only in sample index and seed (so one ``n = k`` request can answer them)."""
    first = requests[0]
    return all(
        r.messages == first.messages and r.settings.model_copy(update={"seed": first.settings.seed}) == first.settings
        for r in requests[1:]
    )


# ----- the whole action distribution (planner option ``policy: score``, issue 11 §3) -------------
@dataclass(frozen=True)
class CandidateScores:
    """The log-likelihood of each candidate answer text given the prompt, and what scoring cost.

    ``prompt_tokens``: the prompt's; ``cached_prompt_tokens``: those served from the KV cache of
    the previous call; ``evaluated_tokens``: every token decoded (prompt tail + candidates)."""

    logliks: tuple[float, ...]
    prompt_tokens: int = 0
    cached_prompt_tokens: int = 0
    evaluated_tokens: int = 0
    latency_s: float = 0.0


def candidate_text(verb: str, parts: Sequence[str]) -> str:
    """The answer text a candidate action is scored as (the ``reasoning: none`` answer format)."""
    return json.dumps({"next_step": {"action": verb, "parts": list(parts)}})


def softmax(logliks: Sequence[float]) -> list[float]:
    """p over the candidates from their log-likelihoods (normalised over the candidates only)."""
    top = max(logliks)
    w = [math.exp(x - top) for x in logliks]
    total = sum(w)
    return [x / total for x in w]
