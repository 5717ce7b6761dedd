"""LLM side of causalplan: prompts, answer parsing, backends, response cache.

Depends only on the core types (objects, pomdp). The planners ``llm`` and ``llm+hcm`` live
in :mod:`causalplan.planners.llm` and :mod:`causalplan.planners.hybrid`.

``causalplan.llm.backends`` is the subpackage of the backends (``import causalplan.llm.backends.base``); the
registered backends are :data:`BACKENDS` (``BACKENDS.entries()``: every one, by name).
"""

from causalplan.errors import TransientBackendError
from causalplan.llm.backends.base import (
    Backend,
    CandidateScores,
    Capabilities,
    GenerationSettings,
    LLMBackend,
    LLMRequest,
    LLMResponse,
    Message,
    as_backend,
)
from causalplan.llm.backends.registry import (
    BACKENDS,
    BackendInfo,
    ResolvedBackend,
    SpecForm,
    match_spec,
    register_backend,
    resolve_spec,
)
from causalplan.llm.backends.scripted import ScriptedBackend
from causalplan.llm.cache import CachedBackend, ResponseCache, cache_key, default_cache_path, open_cache
from causalplan.llm.parsing import ParsedAnswer, answer_schema, parse_answer
from causalplan.llm.prompts import HistoryEntry, build_messages, render
from causalplan.llm.resolve import BACKEND_SPECS, DEFAULT_SPEC, resolve_backend, wrap_backend
from causalplan.llm.wrappers import LoggingBackend, RetryingBackend

__all__ = [
    "BACKENDS",
    "BACKEND_SPECS",
    "DEFAULT_SPEC",
    "Backend",
    "BackendInfo",
    "CachedBackend",
    "CandidateScores",
    "Capabilities",
    "GenerationSettings",
    "HistoryEntry",
    "LLMBackend",
    "LLMRequest",
    "LLMResponse",
    "LoggingBackend",
    "Message",
    "ParsedAnswer",
    "ResolvedBackend",
    "ResponseCache",
    "RetryingBackend",
    "ScriptedBackend",
    "SpecForm",
    "TransientBackendError",
    "answer_schema",
    "as_backend",
    "build_messages",
    "cache_key",
    "default_cache_path",
    "match_spec",
    "open_cache",
    "parse_answer",
    "register_backend",
    "render",
    "resolve_backend",
    "resolve_spec",
    "wrap_backend",
]
