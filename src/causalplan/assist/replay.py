"""Replaying a stored session: its LLM answers are served from the stored steps, so undo and resume
never ask a model again."""

from __future__ import annotations

import math
from collections.abc import Sequence

from causalplan.assist.store import AssistError
from causalplan.llm.backends.base import LLMRequest, LLMResponse
from causalplan.planners.record import LLMCall


class ReplayBackend:
    """Serves the stored LLM answers of a session's steps in order (undo, resume): no model is asked."""

    name = "replay"

    def __init__(self, calls: Sequence[LLMCall]):
        self.calls = list(calls)

    def generate(self, request: LLMRequest) -> LLMResponse:
        if not self.calls:
            raise AssistError("cannot replay the session: a step asks for an LLM answer that was not stored")
        c = self.calls.pop(0)
        p = c.mean_token_probability
        logprobs = None if p is None else ((math.log(p) if p > 0 else -math.inf),)
        return LLMResponse(
            text=c.raw, prompt_tokens=c.prompt_tokens, completion_tokens=c.completion_tokens,
            cached_prompt_tokens=c.cached_prompt_tokens, latency_s=c.latency_s, token_logprobs=logprobs,
            finish_reason=c.finish_reason, response_format=c.response_format, cache_hit=c.cache_hit,
        )


