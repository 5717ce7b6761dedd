"""Planners by name: each declares its options, how it runs and what it is (:class:`PlannerInfo`).

The built-in planners are below. Installed packages add theirs through the entry-point group
``causalplan.planners`` (an entry point names a :class:`PlannerInfo`, or a factory callable
whose options are then not declared), loaded the first time a name is looked up.
:func:`register_planner` adds one at run time; the local executor hands run-time
registrations to its worker processes (:func:`runtime_registrations`,
:func:`install_registrations`), so they work with ``workers > 1`` too.

Heavy planners (LLM, POMCP) are imported only when one is built: the declarations import
nothing but :mod:`causalplan.planners.options`.
"""

from __future__ import annotations

import importlib
import importlib.util
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any, Literal

from causalplan.errors import ConfigError, UnknownPlannerError, did_you_mean
from causalplan.llm.backends.registry import BackendInfo, concurrency_of, match_spec, register_backend, runtime_backends
from causalplan.options import OpenOptions, Options, describe_options, operational_fields, options_text
from causalplan.planners.base import Planner
from causalplan.planners.options import GreedyOptions, HybridOptions, LLMOptions, NoOptions, POMCPHCMOptions, POMCPOptions
from causalplan.plugins import load_plugins

ENTRY_POINT_GROUP = "causalplan.planners"

Concurrency = Literal["process", "thread", "backend"]


@dataclass(frozen=True)
class PlannerInfo:
    """A planner's declaration.

    factory      ``"module:callable"`` (or a callable) taking the options as keywords, returning a Planner
    options      the options model (:class:`~causalplan.options.OpenOptions`: not declared, anything goes)
    concurrency  how the local executor runs it: ``process`` (CPU-bound), ``thread`` (waits on I/O),
                 or ``backend``: as its LLM backend says (threads for HTTP endpoints)
    llm          it asks an LLM;  uses_hcm: it uses the problem's causal model
    oracle       it reads the ground truth (not a real planner: a reference)
    baseline     the planner it is compared with in the report's headline comparison (it without the HCM)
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

    def validate(self, options: dict[str, Any]) -> Options:
        """The options checked against the declaration (ConfigError naming the option otherwise)."""
        return self.options.validated(self.owner, options)

    def runs_in(self, options: dict[str, Any]) -> Literal["process", "thread"]:
        """Where the local executor runs it with these options."""
        if self.concurrency != "backend":
            return self.concurrency
        validated = self.validate(options)
        backend = getattr(validated, "backend_options", None)
        return concurrency_of(getattr(validated, "llm", ""), backend(self.owner) if callable(backend) else None)

    def missing(self, options: dict[str, Any]) -> str | None:
        """What is not installed for it to run (its module, numba, the backend's package), without importing it."""
        if not isinstance(self.factory, str):
            return None
        module = self.factory.partition(":")[0]
        try:
            found = importlib.util.find_spec(module) is not None
        except (ImportError, ValueError):
            found = False
        if not found:
            return f"no module {module}"
        for need in self.requires:
            if importlib.util.find_spec(need) is None:
                return f"needs {need}"
        llm = getattr(self.validate(options), "llm", None) if self.llm else None
        if isinstance(llm, str):
            for need in match_spec(llm)[0].requires:
                if importlib.util.find_spec(need) is None:
                    return f"its LLM backend needs {need}"
        return None

    def declares(self, option: str) -> bool:
        return option in self.options.model_fields

    def operational(self, options: dict[str, Any]) -> set[str]:
        """Which of these options are declared operational (:data:`~causalplan.options.OPERATIONAL`), its
        LLM backend's included: how the work is done (retries, budgets, the cache), not what it computes."""
        names = operational_fields(self.options)
        llm = getattr(self.validate(options), "llm", None) if self.llm else None
        if isinstance(llm, str):
            names |= operational_fields(match_spec(llm)[0].options)
        return names & set(options)

    def build(self, options: dict[str, Any]) -> Planner:
        validated = self.validate(options)
        factory = self.factory
        if isinstance(factory, str):
            module, _, attr = factory.partition(":")
            try:
                factory = getattr(importlib.import_module(module), attr)
            except (ImportError, AttributeError) as exc:
                raise ConfigError(f"planner {self.name!r} is not available: {exc}") from None
        try:
            planner: Planner = factory(**validated.given())
        except TypeError as exc:  # an undeclared plugin's factory refusing an option
            raise ConfigError(f"{self.owner}: {exc}") from None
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

_REGISTRY: dict[str, PlannerInfo] = {p.name: p for p in BUILTIN}
_RUNTIME: dict[str, PlannerInfo] = {}
_entry_points_loaded = False

#: Name -> factory target of every planner known so far (kept for compatibility; prefer :func:`planner_info`).
PLANNERS: dict[str, str] = {p.name: str(p.factory) for p in BUILTIN}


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
    _REGISTRY[name] = info
    _RUNTIME[name] = info
    PLANNERS[name] = str(info.factory)
    return info


def _load_entry_points() -> None:
    global _entry_points_loaded
    if _entry_points_loaded:
        return
    _entry_points_loaded = True
    for ep, loaded in load_plugins(ENTRY_POINT_GROUP, _REGISTRY, "planner"):
        info = loaded if isinstance(loaded, PlannerInfo) else PlannerInfo(ep.name, ep.value)
        _REGISTRY.setdefault(ep.name, replace(info, name=ep.name))
        PLANNERS.setdefault(ep.name, str(info.factory))


def planners() -> dict[str, PlannerInfo]:
    """Every planner: built in, installed (entry points) and registered at run time."""
    _load_entry_points()
    out = dict(_REGISTRY)
    for name, target in PLANNERS.items():  # entries written into PLANNERS directly (old style)
        out.setdefault(name, PlannerInfo(name, target))
    return out


def planner_info(name: str) -> PlannerInfo:
    known = planners()
    if name not in known:
        raise UnknownPlannerError(f"unknown planner {name!r}{did_you_mean(name, known)}; choose one of {', '.join(known)}")
    return known[name]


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


# ----- run-time registrations, for worker processes -------------------------------------------------
Registrations = tuple[list[PlannerInfo], list[BackendInfo]]


def runtime_registrations() -> Registrations:
    """What :func:`register_planner` / ``register_backend`` added in this process (picklable)."""
    return list(_RUNTIME.values()), runtime_backends()


def install_registrations(registrations: Registrations) -> None:
    """Repeat another process's run-time registrations here (a worker initializer)."""
    planner_infos, backend_infos = registrations
    for info in planner_infos:
        register_planner(info.name, info)
    for backend in backend_infos:
        register_backend(backend)


# ----- listings ---------------------------------------------------------------------------------------
def _traits(info: PlannerInfo) -> str:
    traits = [t for t, on in (("LLM", info.llm), ("causal model", info.uses_hcm), ("ground truth", info.oracle)) if on]
    runs = "as its backend says" if info.concurrency == "backend" else f"in a {info.concurrency}"
    base = f"; compared with {info.baseline}" if info.baseline else ""
    return f"uses {', '.join(traits) if traits else 'nothing but the observations'}; runs {runs}{base}"


def text_listing(names: list[str] | None = None) -> str:
    """What ``causalplan planners`` prints: each planner, what it is, and its options."""
    out = []
    for name, info in planners().items():
        if names and name not in names:
            continue
        out += [f"{name} — {info.description or info.factory}", f"  {_traits(info)}", *options_text(info.options), ""]
    return "\n".join(out)


def markdown_table() -> str:
    """The README's planner tables: the planners, then every option with the planners that take it."""
    known = planners()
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
