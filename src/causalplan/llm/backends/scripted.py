"""The scripted backend: answers from a queue, a per-episode script, or a recorded run.

Three ways to give the answers, for exact tests and for re-analysing a stored run without
calling a model:

- **queue** (``ScriptedBackend(answers)``, :meth:`~ScriptedBackend.enqueue`): answers in the
  order requests arrive, whatever episode they belong to. For single-episode tests (feed
  Fig. 8's two answers).
- **per-episode script** (:meth:`~ScriptedBackend.from_file` on a JSON list, a JSONL file or
  one stored episode record; or ``ScriptedBackend(script=[...])``): every episode gets the
  same list, addressed by the request's step — answer *i* for the episode's *i*-th LLM call
  (``LLMRequest.step == i``). A grid with ``llm: scripted:FILE`` therefore gives the same
  results whichever worker plays which episode, in whatever order (``--workers 1`` or not);
  an episode that asks for more answers than the list has fails.
- **replay by episode** (:meth:`~ScriptedBackend.from_file` on several stored episode
  records): each record's answers are addressed by the sample index its steps logged
  (``info.llm.sample_index``, derived from the episode seed) and then by step, so replaying a
  stored run with its config replays each episode's own answers.

Files: a JSON list of answers, a JSONL file (one answer per line, a JSON string or an object
with ``raw``/``text``), or a stored episode record / list of records whose steps carry
``info.llm.raw``. The experiment config hash covers the file's content.
"""

from __future__ import annotations

import json
from collections import deque
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

from causalplan._yaml import read_text_file
from causalplan.errors import BackendError
from causalplan.limits import MAX_SCRIPT_BYTES

from .base import Backend, LLMRequest, LLMResponse

Answer = str | LLMResponse


class ScriptedBackend(Backend):
    """Returns scripted answers (see the module docstring); raises :class:`BackendError` when
    there is none for a request.

    Answers may be strings or :class:`LLMResponse` objects (for token counts and logprobs).
    ``requests`` keeps every request received, for tests.
    """

    name = "scripted"

    def __init__(
        self,
        answers: Iterable[Answer] = (),
        *,
        model: str = "script",
        script: Sequence[Answer] | None = None,
        episodes: Mapping[int, Sequence[Answer]] | None = None,
    ):
        self.model = model
        self._queue: deque[Answer] = deque(answers)
        self._script = list(script) if script is not None else None
        self._episodes = {int(k): list(v) for k, v in episodes.items()} if episodes is not None else None
        if self._queue and (self._script is not None or self._episodes is not None):
            raise BackendError("scripted backend: give queued answers or a per-episode script, not both")
        self.requests: list[LLMRequest] = []

    def enqueue(self, *answers: Answer) -> None:
        if self._script is not None or self._episodes is not None:
            raise BackendError(f"scripted backend {self.model!r} answers per episode; it has no queue")
        self._queue.extend(answers)

    @property
    def remaining(self) -> int:
        """Queued answers not yet returned (0 for a per-episode script)."""
        return len(self._queue)

    @property
    def script(self) -> list[Answer] | None:
        """The per-episode script (answer i for step i), or None."""
        return None if self._script is None else list(self._script)

    def generate(self, request: LLMRequest) -> LLMResponse:
        self.requests.append(request)
        if self._episodes is not None:
            answers = self._episodes.get(request.sample_index)
            if answers is None:
                raise BackendError(
                    f"scripted backend {self.model!r}: no recorded episode with sample index {request.sample_index} "
                    f"({len(self._episodes)} recorded); replay a stored run with the config and seed that recorded it"
                )
            return self._at(answers, request, f" of the episode with sample index {request.sample_index}")
        if self._script is not None:
            return self._at(self._script, request, "")
        if not self._queue:
            raise BackendError(
                f"scripted backend {self.model!r}: no answer left for request {len(self.requests)}; enqueue more answers"
            )
        return self._response(self._queue.popleft())

    def _at(self, answers: Sequence[Answer], request: LLMRequest, which: str) -> LLMResponse:
        if request.step >= len(answers):
            raise BackendError(
                f"scripted backend {self.model!r}: no answer for step {request.step + 1}{which} "
                f"(the script has {len(answers)} per episode)"
            )
        return self._response(answers[request.step])

    def _response(self, answer: Answer) -> LLMResponse:
        if isinstance(answer, LLMResponse):
            return answer
        return LLMResponse(text=answer, model=self.model)

    @classmethod
    def from_file(cls, path: str | Path) -> ScriptedBackend:
        """A per-episode script, or a replay by episode for several stored records (module docstring)."""
        path = Path(path)
        # a regular file only (a FIFO would block, /dev/zero never ends), UTF-8, at most MAX_SCRIPT_BYTES
        text = read_text_file(path, BackendError, max_bytes=MAX_SCRIPT_BYTES)
        try:
            try:
                value: Any = json.loads(text)
            except ValueError:
                try:
                    value = [json.loads(line) for line in text.splitlines() if line.strip()]
                except ValueError as exc:
                    raise BackendError(f"{path}: neither JSON nor JSON lines: {exc}") from None
            records = _records(value)
            try:
                if len(records) > 1:
                    return cls(model=path.name, episodes=_by_episode(records, path))
                return cls(model=path.name, script=_answers(value))
            except ValueError as exc:
                raise BackendError(f"{path}: {exc}") from None
        except RecursionError:  # the decoder and the walk over the value recurse per level
            raise BackendError(
                f"{path}: JSON nested too deeply (lists or objects inside each other, hundreds of levels); "
                "give a list of answers, JSON lines or stored episode records"
            ) from None


def _records(value: Any) -> list[dict[str, Any]]:
    """Stored episode records in a decoded file (a record, or a list of records), else []."""
    def is_record(v: Any) -> bool:
        return isinstance(v, dict) and isinstance(v.get("trajectory", v.get("steps")), list)

    if is_record(value):
        return [value]
    if isinstance(value, list) and value and all(is_record(v) for v in value):
        return list(value)
    return []


def _by_episode(records: list[dict[str, Any]], path: Path) -> dict[int, list[Answer]]:
    """Each record's answers under the sample index its steps logged."""
    episodes: dict[int, list[Answer]] = {}
    for i, record in enumerate(records):
        steps = [s for s in record.get("trajectory", record.get("steps")) or [] if isinstance(s, dict)]
        indexes = {_sample_index(s) for s in steps} - {None}
        name = record.get("episode_key", f"record {i}")
        if len(indexes) != 1:
            raise ValueError(f"{name}: cannot tell which episode it is (its steps log no single llm.sample_index)")
        index = int(indexes.pop())  # type: ignore[arg-type]
        answers = [a for s in steps for a in _from_step(s)]
        if index in episodes and _texts(episodes[index]) != _texts(answers):
            raise ValueError(
                f"{name}: another record has the same sample index {index} but other answers "
                "(records of several planners of one cell): replay one planner's records at a time"
            )
        episodes[index] = answers
    return episodes


def _texts(answers: Sequence[Answer]) -> list[str]:
    return [a.text if isinstance(a, LLMResponse) else a for a in answers]


def _sample_index(step: dict[str, Any]) -> int | None:
    info = step.get("info", step)
    llm = info.get("llm") if isinstance(info, dict) else None
    value = llm.get("sample_index") if isinstance(llm, dict) else None
    return int(value) if isinstance(value, int) else None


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
