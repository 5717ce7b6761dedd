"""Several answers to one prompt (planner option ``samples: k``, issue 11 §2).

The k requests of a step differ only in their sample index (and the seed derived from it), so
each sample has its own response-cache entry. :func:`generate_many` hands them to a backend's
``generate_many(requests)`` when it has one — the wrappers pass it on (the cache asks only for
the samples it does not hold), the OpenAI-compatible backend sends one request with ``n = k``,
the embedded model decodes them as batched sequences sharing the prompt's KV cache (``batch:
true``; without it, in turn) — and otherwise asks for them one after the other (the fallback:
k calls, each with its own sample index).
"""

from __future__ import annotations

from collections.abc import Sequence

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
