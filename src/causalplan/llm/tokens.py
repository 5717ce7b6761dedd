"""A request's tokens counted before it is sent: the model's own tokenizer where one is known and installed
offline, else an estimate that says it is one.

- OpenAI's models (``gpt-4o``, ``o1``, ``o3-mini``, ``o4-mini``, ``gpt-4.1``, ``gpt-5`` → ``o200k_base``;
  ``gpt-4``, ``gpt-3.5`` → ``cl100k_base``) with the package ``bpe-openai`` (MIT; its wheels carry the
  encodings, so it needs no download — tiktoken fetches them from the network on first use, which an offline
  machine cannot), plus OpenAI's chat framing: 3 tokens a message and 3 that prime the reply.
- The embedded model with its own llama.cpp tokenizer and chat template (:func:`counter_of`, from the backend:
  ``EmbeddedBackend.count_prompt_tokens``).
- Anything else (DeepSeek, Gemini, a model behind a local server) by :data:`CHARS_PER_TOKEN` characters a
  token, labelled ``estimate``.
"""

from __future__ import annotations

import functools
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from .backends.base import Message

#: The estimate's rate where no tokenizer is known: about 4 characters of English a token (OpenAI's rule of thumb).
CHARS_PER_TOKEN = 4.0
#: OpenAI's chat framing: tokens per message, and those priming the assistant's reply.
_PER_MESSAGE, _REPLY = 3, 3

_O200K = re.compile(r"^(gpt-4o|o\d|gpt-4\.1|gpt-4\.5|gpt-5|chatgpt-4o)", re.IGNORECASE)
_CL100K = re.compile(r"^(gpt-4|gpt-3\.5)", re.IGNORECASE)


@dataclass(frozen=True)
class TokenCounter:
    """Counts the prompt tokens of a chat request. ``how`` says with what (``o200k_base (bpe-openai)``,
    ``llama.cpp tokenizer``, ``estimate: 4 characters a token``); ``exact``: a tokenizer, not an estimate."""

    how: str
    exact: bool
    count_text: Callable[[str], int]
    per_message: int = 0
    reply: int = 0

    def count(self, messages: Sequence[Message]) -> int:
        return sum(self.count_text(m.content) + self.per_message for m in messages) + self.reply


def estimate_text_tokens(text: str) -> int:
    return max(1, round(len(text) / CHARS_PER_TOKEN)) if text else 0


ESTIMATE = TokenCounter(f"estimate: {CHARS_PER_TOKEN:g} characters a token", False, estimate_text_tokens)


def openai_encoding(model: str) -> str | None:
    """The tiktoken encoding of an OpenAI model name (None: not an OpenAI model this knows)."""
    name = model.strip().rsplit("/", 1)[-1]
    if _O200K.match(name):
        return "o200k_base"
    if _CL100K.match(name):
        return "cl100k_base"
    return None


@functools.cache
def _bpe_encoding(name: str) -> Any:
    try:
        import bpe_openai
    except ImportError:
        return None
    try:
        return bpe_openai.get_encoding(name)
    except Exception:  # an encoding this version lacks
        return None


def counter_for(model: str) -> TokenCounter:
    """The counter for a model name: OpenAI's tokenizer where known and installed, else :data:`ESTIMATE`."""
    encoding = openai_encoding(model)
    enc = _bpe_encoding(encoding) if encoding else None
    if enc is None:
        return ESTIMATE
    return TokenCounter(f"{encoding} (bpe-openai)", True, lambda text: len(enc.encode(text)), _PER_MESSAGE, _REPLY)


def counter_of(backend: Any) -> TokenCounter:
    """The counter for a built backend: its own (``count_prompt_tokens(messages)``, e.g. the embedded model's
    llama.cpp tokenizer) when it has one, else :func:`counter_for` its model name."""
    own = getattr(backend, "count_prompt_tokens", None)
    inner = backend
    while own is None and hasattr(inner, "inner"):  # a wrapped backend
        inner = inner.inner
        own = getattr(inner, "count_prompt_tokens", None)
    if callable(own):
        return _OwnCounter("llama.cpp tokenizer and chat template", True, estimate_text_tokens, counter=own)
    return counter_for(str(getattr(backend, "model", "")))


@dataclass(frozen=True)
class _OwnCounter(TokenCounter):
    counter: Callable[[Sequence[Message]], int] | None = None

    def count(self, messages: Sequence[Message]) -> int:
        assert self.counter is not None
        return int(self.counter(messages))
