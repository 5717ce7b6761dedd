"""Planners by name: each declares its options, how it runs and what it is
(:class:`~causalplan.planners.info.PlannerInfo`).

The built-in declarations are in :mod:`causalplan.planners.builtin`; they, installed plugins (entry-point
group ``causalplan.planners``: an entry point names a ``PlannerInfo``, or a bare factory whose options are then
read from its signature) and run-time registrations (:func:`register_planner`) live in one
:class:`~causalplan.plugins.Registry` (:data:`REGISTRY`), by declared name. The local and Ray executors hand
run-time registrations to their workers (:func:`runtime_registrations`, :func:`install_registrations`), so
they work with ``workers > 1`` too. See ``docs/plugins.md``.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import replace
from typing import Any

from causalplan.errors import ConfigError, UnknownPlannerError
from causalplan.llm.backends.registry import BACKENDS, BackendInfo, match_spec
from causalplan.options import OpenOptions, describe_options, options_text
from causalplan.planners.base import Planner

# The declarations, re-exported: plugins and tests read them from here as before they had their own modules.
from causalplan.planners.builtin import BUILTIN
from causalplan.planners.info import Concurrency, PlannerInfo
from causalplan.plugins import Refused, Registry

__all__ = [
    "BUILTIN", "ENTRY_POINT_GROUP", "REGISTRY", "Concurrency", "PlannerInfo", "Registrations", "baseline_of",
    "install_registrations", "make_planner", "markdown_table", "planner_info", "planner_names", "planners",
    "plugin_distributions", "register_planner", "runtime_registrations", "text_listing",
]

ENTRY_POINT_GROUP = "causalplan.planners"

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
    info = REGISTRY.get(name)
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
    chosen = {n: REGISTRY.get(n) for n in names} if names else planners()
    for name, info in chosen.items():
        if info is None:
            continue
        out += [f"{name} — {info.description or info.factory}", f"  {_traits(info)}"]
        out += [*REGISTRY.notes(name), *_options_lines(info), ""]
    return "\n".join(out)


def markdown_table() -> str:
    """The planner tables of the reference page (reference/planners.md): the built-in planners (whatever else
    is installed), then every option with the planners that take it."""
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
