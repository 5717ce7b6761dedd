"""Several answers to one prompt (planner option ``samples: k``).

The k requests of a step differ only in their sample index (and the seed derived from it), so
each sample has its own response-cache entry. :func:`generate_many` hands them to the backend's
``generate_many(requests)`` — the wrappers pass it on (the cache asks only for the samples it does
not hold), the OpenAI-compatible backend sends one request with ``n = k``, and
:class:`~causalplan.llm.backends.base.Backend`'s default asks for them one after the other (k calls,
each with its own sample index) — the embedded model's way: every sample after the first finds the
prompt in its KV cache and decodes only its answer.

Scoring (``policy: score``): a backend whose capabilities declare ``scoring`` (the embedded model)
gives the log-likelihood of every candidate action's answer text (``score_candidates(messages, texts)
-> CandidateScores``); p_LLM is their softmax over the candidates (:func:`softmax`).
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence

from .backends.base import CandidateScores, LLMBackend, LLMRequest, LLMResponse

__all__ = ["CandidateScores", "candidate_text", "generate_many", "same_prompt", "softmax"]


def generate_many(backend: LLMBackend, requests: Sequence[LLMRequest]) -> list[LLMResponse]:
    """The answers to ``requests``, in order: one call to ``backend.generate_many`` (one request: ``generate``)."""
    if not requests:
        return []
    if len(requests) == 1:
        return [backend.generate(requests[0])]
    responses = list(backend.generate_many(list(requests)))
    if len(responses) != len(requests):
        raise ValueError(f"generate_many returned {len(responses)} answers for {len(requests)} requests")
    return responses


def same_prompt(requests: Sequence[LLMRequest]) -> bool:
    """Whether the requests differ only in sample index and seed (so one ``n = k`` request can answer them)."""
    first = requests[0]
    return all(
        r.messages == first.messages and r.settings.model_copy(update={"seed": first.settings.seed}) == first.settings
        for r in requests[1:]
    )


# ----- the whole action distribution (planner option ``policy: score``) ------------------------
def candidate_text(verb: str, parts: Sequence[str]) -> str:
    """The answer text a candidate action is scored as (the ``reasoning: none`` answer format)."""
    return json.dumps({"next_step": {"action": verb, "parts": list(parts)}})


def softmax(logliks: Sequence[float]) -> list[float]:
    """p over the candidates from their log-likelihoods (normalised over the candidates only)."""
    top = max(logliks)
    w = [math.exp(x - top) for x in logliks]
    total = sum(w)
    return [x / total for x in w]
