"""The scripted backend: answers from a list (``enqueue``) or replayed from a recorded run.

For exact tests (feed Fig. 8's two answers) and for re-analysing a stored run without
calling a model: :meth:`ScriptedBackend.from_file` reads a JSON list of answers, a JSONL
file (one answer per line, a JSON string or an object with ``raw``/``text``), or a stored
episode record / list of records whose steps carry ``info.llm.raw``.
"""

from __future__ import annotations

import json
from collections import deque
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from causalplan.errors import BackendError

from .base import LLMRequest, LLMResponse


class ScriptedBackend:
    """Returns queued answers in order; raises :class:`BackendError` when the queue is empty.

    Answers may be strings or :class:`LLMResponse` objects (for token counts and logprobs).
    ``requests`` keeps every request received, for tests.
    """

    name = "scripted"
    default_constrained = False

    def __init__(self, answers: Iterable[str | LLMResponse] = (), *, model: str = "script"):
        self.model = model
        self._queue: deque[str | LLMResponse] = deque(answers)
        self.requests: list[LLMRequest] = []

    def enqueue(self, *answers: str | LLMResponse) -> None:
        self._queue.extend(answers)

    @property
    def remaining(self) -> int:
        return len(self._queue)

    def generate(self, request: LLMRequest) -> LLMResponse:
        self.requests.append(request)
        if not self._queue:
            raise BackendError(
                f"scripted backend {self.model!r}: no answer left for request {len(self.requests)}; enqueue more answers"
            )
        answer = self._queue.popleft()
        if isinstance(answer, LLMResponse):
            return answer
        return LLMResponse(text=answer, model=self.model)

    @classmethod
    def from_file(cls, path: str | Path) -> ScriptedBackend:
        path = Path(path)
        try:
            text = path.read_text(encoding="utf-8")
        except OSError as exc:
            raise BackendError(f"cannot read scripted answers from {path}: {exc}") from None
        try:
            answers = _answers(json.loads(text))
        except ValueError:
            try:
                answers = [a for line in text.splitlines() if line.strip() for a in _answers(json.loads(line))]
            except ValueError as exc:
                raise BackendError(f"{path}: neither JSON nor JSON lines: {exc}") from None
        return cls(answers, model=path.name)


def _answers(value: Any) -> list[str | LLMResponse]:
    """Answers in a decoded file: a string, a list, a record with steps, or a response dict."""
    if isinstance(value, str):
        return [value]
    if isinstance(value, list):
        return [a for item in value for a in _answers(item)]
    if isinstance(value, dict):
        steps = value.get("trajectory", value.get("steps"))
        if isinstance(steps, list):
            return [a for s in steps if isinstance(s, dict) for a in _from_step(s)]
        if "llm" in value or "info" in value:
            return _from_step(value)
        for key in ("raw", "text"):
            if isinstance(value.get(key), str):
                fields = {k: v for k, v in value.items() if k in LLMResponse.model_fields}
                fields["text"] = value[key]
                return [LLMResponse.model_validate(fields)]
    raise ValueError(f"no answer in {str(value)[:80]!r}")


def _from_step(step: dict[str, Any]) -> list[str | LLMResponse]:
    info = step.get("info", step)
    llm = info.get("llm") if isinstance(info, dict) else None
    if not isinstance(llm, dict) or not isinstance(llm.get("raw"), str):
        return []
    fields: dict[str, Any] = {"text": llm["raw"]}
    for key in ("prompt_tokens", "completion_tokens", "cached_prompt_tokens", "latency_s"):
        if llm.get(key) is not None:
            fields[key] = llm[key]
    if llm.get("token_logprobs"):
        fields["token_logprobs"] = tuple(llm["token_logprobs"])
    return [LLMResponse.model_validate(fields)]
