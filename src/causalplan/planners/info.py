"""What a planner declares (:class:`PlannerInfo`): its factory, options, how it runs and what it is. The registry
that holds the declarations is :mod:`causalplan.planners.registry`; the built-in ones are in
:mod:`causalplan.planners.builtin`.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, Literal

from causalplan.errors import ConfigError
from causalplan.llm.backends.registry import concurrency_of, match_spec
from causalplan.options import OpenOptions, Options, operational_fields
from causalplan.planners.base import Planner
from causalplan.plugins import Refused, load_factory, missing_modules, signature_options

Concurrency = Literal["process", "thread", "backend"]

#: Options models read from bare factories' signatures, by factory (read once per process).
_SIGNATURES: dict[Any, type[Options]] = {}


@dataclass(frozen=True)
class PlannerInfo:
    """A planner's declaration.

    name         the name it is known and stored by (whatever its entry point is called)
    factory      ``"module:callable"`` (or a callable) taking the options as keywords, returning a Planner
    options      the options model (the default, :class:`~causalplan.options.OpenOptions`: read from the
                 factory's signature, :func:`~causalplan.plugins.signature_options`)
    concurrency  how the local executor runs it: ``process`` (CPU-bound), ``thread`` (waits on I/O),
                 or ``backend``: as its LLM backend says (threads for HTTP endpoints)
    llm          it asks an LLM;  uses_hcm: it uses the problem's causal model
    oracle       it reads the ground truth (not a real planner: a reference)
    baseline     the planner it is compared with in the report's headline comparison (it without the HCM)
    requires     modules it needs (checked without importing them: ``causalplan planners`` says what is missing)
    warm         ``"module:callable"`` (or a callable) the local executor runs once in its own process before it
                 starts worker processes for the planner: e.g. to fill a compile cache once, so that the workers
                 load it instead of all compiling at the same time
    """

    name: str
    factory: str | Callable[..., Planner]
    options: type[Options] = OpenOptions
    description: str = ""
    concurrency: Concurrency = "process"
    llm: bool = False
    uses_hcm: bool = False
    oracle: bool = False
    baseline: str | None = None
    requires: tuple[str, ...] = ()
    warm: str | Callable[[], None] | None = None

    @property
    def owner(self) -> str:
        return f"planner {self.name}"

    @property
    def declared(self) -> type[Options]:
        """The options model: the declared one, else the factory's signature's (ConfigError if it has none)."""
        if self.options is not OpenOptions:
            return self.options
        key = self.factory
        if key not in _SIGNATURES:
            try:
                _SIGNATURES[key] = signature_options(load_factory(self.factory, self.owner), self.owner)
            except Refused as exc:
                raise ConfigError(str(exc)) from None
        return _SIGNATURES[key]

    def validate(self, options: Mapping[str, Any]) -> Options:
        """The options checked against the declaration (ConfigError naming the option otherwise)."""
        return self.declared.validated(self.owner, options)

    def runs_in(self, options: dict[str, Any]) -> Literal["process", "thread"]:
        """Where the local executor runs it with these options."""
        if self.concurrency != "backend":
            return self.concurrency
        validated = self.validate(options)
        backend = getattr(validated, "backend_options", None)
        return concurrency_of(getattr(validated, "llm", ""), backend(self.owner) if callable(backend) else None)

    def llm_spec(self, options: Mapping[str, Any]) -> str | None:
        """The LLM spec these options name (None: not an LLM planner, or a backend object)."""
        llm = getattr(self.validate(options), "llm", None) if self.llm else None
        return llm if isinstance(llm, str) else None

    def missing(self, options: dict[str, Any]) -> str | None:
        """What is not installed for it to run (its module, numba, the backend's package), without importing it."""
        gone = missing_modules(self)
        if gone is not None:
            return gone
        spec = self.llm_spec(options)
        if spec is not None:
            need = missing_modules(match_spec(spec)[0])
            if need is not None:
                return f"its LLM backend {need}"
        return None

    def declares(self, option: str) -> bool:
        return option in self.declared.model_fields

    def operational(self, options: dict[str, Any]) -> set[str]:
        """Which of these options are declared operational (:data:`~causalplan.options.OPERATIONAL`), its
        LLM backend's included: how the work is done (retries, budgets, the cache), not what it computes."""
        names = operational_fields(self.declared)
        spec = self.llm_spec(options)
        if spec is not None:
            names |= operational_fields(match_spec(spec)[0].options)
        return names & set(options)

    def build(self, options: dict[str, Any]) -> Planner:
        """The planner, its options checked first; it carries the declared name (the one rule: what is stored)."""
        validated = self.validate(options)
        factory = load_factory(self.factory, f"planner {self.name!r}")
        try:
            planner: Planner = factory(**validated.given())
        except TypeError as exc:  # a declaration whose factory does not take the options it declares
            raise ConfigError(f"{self.owner}: its factory does not take the options its declaration lists ({exc})") from None
        if getattr(planner, "name", None) != self.name:
            try:
                planner.name = self.name  # type: ignore[misc]
            except AttributeError:
                raise ConfigError(
                    f"{self.owner}: its factory made a planner named {getattr(planner, 'name', None)!r} that cannot be "
                    f"renamed; a planner is stored under its declared name, so name it {self.name!r}"
                ) from None
        return planner
