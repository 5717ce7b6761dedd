"""What an LLM backend declares (:class:`BackendInfo`): its spec forms (:class:`SpecForm`), its options, how to
build it and how the local executor runs planners that use it. The registry that holds the declarations is
:mod:`causalplan.llm.backends.registry`; the built-in ones are in :mod:`causalplan.llm.backends.builtin`.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

from causalplan.options import Options
from causalplan.plugins import load_factory

from .base import LLMBackend


@dataclass(frozen=True)
class SpecForm:
    """One way of writing a spec: ``form`` as documented (``openai:MODEL``) and the regular
    expression it stands for; named groups set the backend options of the same name."""

    form: str
    regex: str

    def match(self, spec: str) -> dict[str, str] | None:
        m = re.fullmatch(self.regex, spec, flags=re.IGNORECASE | re.DOTALL)
        return None if m is None else {k: v for k, v in m.groupdict().items() if v is not None}

    @property
    def literal_length(self) -> int:
        """How much of the form is fixed text (placeholders are upper-case words)."""
        return len(re.sub(r"[A-Z]{2,}", "", self.form))


@dataclass(frozen=True)
class BackendInfo:
    """A backend's declaration.

    ``factory`` is a callable or ``"module:callable"`` taking the validated options as
    keywords and returning an :class:`~causalplan.llm.backends.base.LLMBackend`.
    ``concurrency``: how the local executor runs a planner using it (``thread`` for HTTP), or a
    callable of the validated options that says it.
    ``files``: the options that name an input file (a config resolves them against its folder and
    its hash covers their content).
    """

    name: str
    description: str
    forms: tuple[SpecForm, ...]
    options: type[Options]
    factory: str | Callable[..., LLMBackend]
    concurrency: Literal["process", "thread"] | Callable[[Options], Literal["process", "thread"]] = "process"
    requires: tuple[str, ...] = ()  # importable modules it needs (checked without importing them)
    files: tuple[str, ...] = ()  # options that name an input file (model_path, file)

    def build(self, options: Options) -> LLMBackend:
        factory = load_factory(self.factory, f"LLM backend {self.name!r}")
        backend: LLMBackend = factory(**{k: getattr(options, k) for k in type(options).model_fields})
        return backend
