"""Planners by name: each declares its options, how it runs and what it is (:class:`PlannerInfo`).

The built-in planners are below; they, installed plugins (entry-point group ``causalplan.planners``:
an entry point names a :class:`PlannerInfo`, or a bare factory whose options are then read from
its signature) and run-time registrations (:func:`register_planner`) live in one
:class:`~causalplan.plugins.Registry` (:data:`REGISTRY`), by declared name. The local and Ray
executors hand run-time registrations to their workers (:func:`runtime_registrations`,
:func:`install_registrations`), so they work with ``workers > 1`` too. See ``docs/plugins.md``.

Heavy planners (LLM, POMCP) are imported only when one is built: the declarations import
nothing but :mod:`causalplan.planners.options`.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, replace
from typing import Any, Literal

from causalplan.errors import ConfigError, UnknownPlannerError
from causalplan.llm.backends.registry import BACKENDS, BackendInfo, concurrency_of, match_spec
from causalplan.options import OpenOptions, Options, describe_options, operational_fields, options_text
from causalplan.planners.base import Planner
from causalplan.planners.options import GreedyOptions, HybridOptions, LLMOptions, NoOptions, POMCPHCMOptions, POMCPOptions
from causalplan.plugins import Refused, Registry, load_factory, missing_modules, signature_options

ENTRY_POINT_GROUP = "causalplan.planners"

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


_LLM_DOC = "asks the LLM for the next action each step"

BUILTIN: tuple[PlannerInfo, ...] = (
    PlannerInfo("greedy", "causalplan.planners.greedy:GreedyPlanner", GreedyOptions,
                "Greedy on the factored belief: acts on the attribute of highest belief (the ceiling without extra knowledge).",
                uses_hcm=True),
    PlannerInfo("random", "causalplan.planners.random_planner:RandomPlanner", NoOptions,
                "Uniform over the actions not yet tried: the no-knowledge reference."),
    PlannerInfo("oracle", "causalplan.planners.oracle:OraclePlanner", NoOptions,
                "Knows the hidden truth and acts only on true attributes: the maximum.", oracle=True),
    PlannerInfo("llm", "causalplan.planners.llm:LLMPlanner", LLMOptions,
                "The paper's LLM planner (§3.2): the LLM's action, executed as is.", concurrency="backend", llm=True),
    PlannerInfo("llm+hcm", "causalplan.planners.hybrid:HybridPlanner", HybridOptions,
                "The paper's hybrid (§3.3): the LLM's suggestion weighed by the causal model through a factored belief.",
                concurrency="backend", llm=True, uses_hcm=True, baseline="llm"),
    PlannerInfo("pomcp", "causalplan.planners.pomcp:pomcp_planner", POMCPOptions,
                "POMCP of Basu et al. (2025) from the uninformative prior (numba).", requires=("numba",)),
    PlannerInfo("pomcp+hcm", "causalplan.planners.pomcp:pomcp_hcm_planner", POMCPHCMOptions,
                "POMCP of Basu et al. (2025) from the causal-model prior α / 1 − α (numba).", uses_hcm=True,
                baseline="pomcp", requires=("numba",)),
)

def _coerce(entry_point: str, loaded: Any) -> PlannerInfo:
    """What a ``causalplan.planners`` entry point names, as a declaration (a bare factory: by the entry point's name)."""
    if isinstance(loaded, PlannerInfo):
        info = loaded
    elif callable(loaded):
        info = PlannerInfo(entry_point, loaded)
    else:
        raise Refused(f"names a {type(loaded).__name__}, neither a PlannerInfo nor a factory")
    if info.options is OpenOptions:
        try:
            info.declared  # noqa: B018 - a factory whose options cannot be read is refused now, in the listing
        except ConfigError as exc:
            raise Refused(str(exc).removeprefix(f"{info.owner}: ")) from None
    return info


#: The planners: built in, installed (entry points) and registered at run time.
REGISTRY: Registry[PlannerInfo] = Registry("planner", ENTRY_POINT_GROUP, BUILTIN, _coerce)


def register_planner(name: str, target: str | Callable[..., Planner] | PlannerInfo, **declaration: Any) -> PlannerInfo:
    """Make ``name`` available to :func:`make_planner`, in this process and in worker processes.

    ``target`` is a :class:`PlannerInfo`, or the factory (``"module:callable"`` or a callable)
    with the rest of the declaration as keywords (``options=MyOptions, concurrency="thread"``…).
    A worker process imports ``target`` and the options model by name, so both must live in an
    importable module (not ``__main__`` of a script run with ``python -c``).
    """
    info = target if isinstance(target, PlannerInfo) else PlannerInfo(name, target, **declaration)
    if info.name != name:
        info = replace(info, name=name)
    return REGISTRY.register(info)


def planners() -> dict[str, PlannerInfo]:
    """Every planner: built in, installed (entry points) and registered at run time."""
    return REGISTRY.entries()


def planner_info(name: str) -> PlannerInfo:
    info = REGISTRY.get(name)
    if info is None:
        raise UnknownPlannerError(REGISTRY.unknown(name))
    return info


def baseline_of(name: str) -> str | None:
    """The planner ``name`` is compared with in the headline comparison (None: none, or not installed)."""
    info = planners().get(name)
    return info.baseline if info is not None else None


def planner_names() -> list[str]:
    return list(planners())


def make_planner(name: str, **options: Any) -> Planner:
    """Build a planner by name, e.g. ``make_planner("greedy", prior="none")``; options are checked
    against its declaration first (one-line :class:`ConfigError` naming the option)."""
    return planner_info(name).build(options)


def plugin_distributions(name: str, options: Mapping[str, Any]) -> list[dict[str, str]]:
    """The distributions (name, version) of the plugins planner ``name`` with these options uses: the
    planner's and its LLM backend's, where they are not built in (an episode's provenance ``plugins``)."""
    found = set()
    dist = REGISTRY.distribution(name)
    if dist is not None:
        found.add(dist)
    info = REGISTRY.entries().get(name)
    spec = info.llm_spec(options) if info is not None else None
    if spec is not None:
        dist = BACKENDS.distribution(match_spec(spec)[0].name)
        if dist is not None:
            found.add(dist)
    return [{"name": n, "version": v} for n, v in sorted(found)]


# ----- run-time registrations, for worker processes -------------------------------------------------
Registrations = tuple[list[PlannerInfo], list[BackendInfo]]


def runtime_registrations() -> Registrations:
    """What :func:`register_planner` / ``register_backend`` added in this process (picklable)."""
    return REGISTRY.runtime(), BACKENDS.runtime()


def install_registrations(registrations: Registrations) -> None:
    """Repeat another process's run-time registrations here (a worker initializer, a Ray task)."""
    planner_infos, backend_infos = registrations
    REGISTRY.install(planner_infos)
    BACKENDS.install(backend_infos)


# ----- listings ---------------------------------------------------------------------------------------
def _traits(info: PlannerInfo) -> str:
    traits = [t for t, on in (("LLM", info.llm), ("causal model", info.uses_hcm), ("ground truth", info.oracle)) if on]
    runs = "as its backend says" if info.concurrency == "backend" else f"in a {info.concurrency}"
    base = f"; compared with {info.baseline}" if info.baseline else ""
    return f"uses {', '.join(traits) if traits else 'nothing but the observations'}; runs {runs}{base}"


def _options_lines(info: PlannerInfo) -> list[str]:
    try:
        model = info.declared
    except ConfigError as exc:
        return [f"  options: cannot be read ({exc})"]
    lines = options_text(model)
    if model is not info.options:
        lines.insert(0, "  options (read from the factory's signature, not declared):")
    return lines


def text_listing(names: list[str] | None = None) -> str:
    """What ``causalplan planners`` prints: each planner, what it is, and its options; where it comes from
    when a plugin provides it, and what is missing when it cannot run here."""
    out = []
    for name, info in planners().items():
        if names and name not in names:
            continue
        out += [f"{name} — {info.description or info.factory}", f"  {_traits(info)}"]
        out += [*REGISTRY.notes(name), *_options_lines(info), ""]
    return "\n".join(out)


def markdown_table() -> str:
    """The README's planner tables: the built-in planners (whatever else is installed), then every
    option with the planners that take it."""
    known = {p.name: p for p in BUILTIN}
    lines = ["| planner | what it is | uses | options |", "|---|---|---|---|"]
    for name, info in known.items():
        traits = [t for t, on in (("LLM", info.llm), ("HCM", info.uses_hcm), ("ground truth", info.oracle)) if on]
        opts = ", ".join(f"`{o}`" for o in info.options.model_fields) or "—"
        lines.append(f"| `{name}` | {info.description} | {', '.join(traits) or '—'} | {opts} |")
    lines += ["", "| option | values | default | planners | description |", "|---|---|---|---|---|"]
    seen: dict[str, tuple[tuple[str, str, str, str], list[str]]] = {}
    for name, info in known.items():
        for row in describe_options(info.options):
            seen.setdefault(row[0], (row, []))[1].append(name)
    for opt, (row, names) in seen.items():
        _, kind, default, desc = row
        lines.append(f"| `{opt}` | {kind} | {default} | {', '.join(names)} | {desc} |")
    return "\n".join(lines) + "\n"
