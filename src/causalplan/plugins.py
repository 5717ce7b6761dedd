"""One registry for what can be plugged in — planners and LLM backends (:class:`Registry`).

A registry holds declarations (:class:`~causalplan.planners.registry.PlannerInfo`,
:class:`~causalplan.llm.backends.registry.BackendInfo`): the built-in ones, those installed
packages declare through an entry-point group (loaded the first time the registry is read) and
those registered at run time. Run-time registrations go with the work: the local executor hands
:meth:`Registry.runtime` to its worker processes, the Ray executor to every task, and both repeat
them there with :meth:`Registry.install`; installed plugins are found by every process from the
package metadata (on every machine that runs episodes they must be installed).

**One name rule**: an entry is known by its declared name, whatever its entry point is called
(an entry point ``misnamed = pkg:PLANNER`` whose ``PLANNER.name`` is ``thompson`` is the planner
``thompson``; ``misnamed`` is unknown, and the error says which name it declares). An installed
entry named like a built-in is not used by that name (the built-in is): :meth:`Registry.problems`
says so in one line, ``causalplan planners`` / ``backends`` print it, and the first lookup of that
name logs it. **Two installed entries declaring one name** are both refused by that name: a lookup of
it is an error naming both distributions — never "the distribution whose name sorts first", which
would let installing an unrelated package swap a plugin in silently. A registration at run time
replaces an entry of its name (it is an explicit call).

**Qualified names**: every installed entry is also known as ``DIST:NAME`` (:func:`qualified_name`:
its distribution's normalised name, a colon, its declared name; ``cp-tools:thompson``), which chooses
it whatever else is installed; an entry chosen so is renamed to it (what is stored says which plugin
played). Entries that are not used by their plain name (a clash, a built-in's name) are listed under
their qualified names only. A colon in a planner name or a spec is a qualifier only when what precedes
it is a distribution that provides entries of this registry (:meth:`Registry.split_qualified`).

A planner entry point may name a bare factory instead of a declaration: its options are then the
keyword parameters of its signature (:func:`signature_options`), checked like declared ones; a
factory that takes ``**kwargs`` is refused (its options cannot be checked), with a line saying how
to declare them.

Distributions: each installed entry keeps the distribution (name, version) that declared it, and
:meth:`Registry.distribution` finds the one of a run-time registration from its factory's module;
episodes store them in their provenance (``plugins``), and the response cache keys a plugin backend's
answers on them (:func:`plugin_key`: a new version of the plugin is asked again, never served the old
version's answers).
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import hashlib
import importlib
import importlib.metadata
import importlib.util
import inspect
import json
import logging
import re
import typing
from collections.abc import Callable, Iterable, Iterator, Mapping
from pathlib import Path
from typing import Any, Generic, Protocol, TypeVar

from pydantic import Field, create_model

from causalplan.digest import file_digest
from causalplan.errors import ConfigError, did_you_mean
from causalplan.options import Options

log = logging.getLogger("causalplan")

#: The tutorial a refusal points to.
PLUGINS_DOC = "docs/plugins.md"

Distribution = tuple[str, str]

#: What separates a distribution from a declared name in a qualified name (``cp-tools:thompson``).
QUALIFIER = ":"


def canonical_distribution(name: str) -> str:
    """A distribution's name as pip compares it (PEP 503: lower case, runs of ``-_.`` as one ``-``)."""
    return re.sub(r"[-_.]+", "-", name).lower()


def qualified_name(dist: str, name: str) -> str:
    """``DIST:NAME``: the entry ``name`` of distribution ``dist``, whatever else is installed."""
    return f"{canonical_distribution(dist)}{QUALIFIER}{name}"


class Entry(Protocol):
    """What a registry holds: a frozen declaration with a name, a factory and the modules it needs."""

    @property
    def name(self) -> str: ...

    @property
    def factory(self) -> str | Callable[..., Any]: ...

    @property
    def requires(self) -> tuple[str, ...]: ...


E = TypeVar("E", bound=Entry)


class Refused(Exception):
    """An installed entry that cannot be used (the message is its one line)."""


def load_factory(factory: str | Callable[..., Any], who: str) -> Callable[..., Any]:
    """The callable a declaration's ``factory`` names (``"module:callable"`` is imported now)."""
    if not isinstance(factory, str):
        return factory
    module, _, attr = factory.partition(":")
    try:
        loaded = getattr(importlib.import_module(module), attr)
    except (ImportError, AttributeError) as exc:
        raise ConfigError(f"{who} is not available: {exc}") from None
    if not callable(loaded):
        raise ConfigError(f"{who}: its factory {factory} is not callable")
    return typing.cast(Callable[..., Any], loaded)


def missing_modules(entry: Entry) -> str | None:
    """What is not installed for ``entry`` to run (its factory's module, a module it requires), without importing it."""
    if isinstance(entry.factory, str) and not _findable(entry.factory.partition(":")[0]):
        return f"no module {entry.factory.partition(':')[0]}"
    for need in entry.requires:
        if not _findable(need):
            return f"needs {need}"
    return None


def _findable(module: str) -> bool:
    try:
        return importlib.util.find_spec(module) is not None
    except (ImportError, ValueError):
        return False


# ----- options of a bare factory --------------------------------------------------------------------
class SignatureOptions(Options):
    """Base of the options models read from a bare factory's signature (:func:`signature_options`)."""

    factory_name: typing.ClassVar[str] = ""


def signature_options(factory: Callable[..., Any], who: str) -> type[SignatureOptions]:
    """The options model of a bare factory: one option per keyword parameter, typed by its annotation
    (any value where it has none), its default the parameter's (required where it has none).

    A factory that takes ``**kwargs`` is refused: nothing could tell its options from a typo."""
    target = factory.__init__ if inspect.isclass(factory) else factory
    try:
        params = list(inspect.signature(factory).parameters.values())
    except (TypeError, ValueError):
        raise Refused(f"{who}: its factory's signature cannot be read; {_declare_hint(who)}") from None
    try:
        hints = typing.get_type_hints(target)
    except Exception:  # an annotation that names what is not importable here: no type check for it
        hints = {}
    fields: dict[str, Any] = {}
    for p in params:
        if p.kind is inspect.Parameter.VAR_KEYWORD:
            raise Refused(f"{who}: its factory takes **{p.name}, so its options cannot be checked; {_declare_hint(who)}")
        if p.kind in (inspect.Parameter.VAR_POSITIONAL, inspect.Parameter.POSITIONAL_ONLY):
            continue
        default = ... if p.default is inspect.Parameter.empty else p.default
        fields[p.name] = (hints.get(p.name, Any), Field(default, description="A parameter of the factory (not declared)."))
    name = getattr(factory, "__qualname__", "factory")
    model = create_model(f"{name}Options", __base__=SignatureOptions, **fields)
    model.factory_name = name
    return model


def _declare_hint(who: str) -> str:
    return f"declare its options instead (an Options model in its declaration, see {PLUGINS_DOC})"


# ----- the registry ---------------------------------------------------------------------------------
class Registry(Generic[E]):
    """Built-in, installed (entry points of ``group``) and run-time entries of one ``kind``, by declared name.

    ``coerce(entry_point_name, loaded)`` turns what an entry point names into an entry, or raises
    :class:`Refused` with the line that says why it cannot be used."""

    def __init__(self, kind: str, group: str, builtin: Iterable[E], coerce: Callable[[str, Any], E]):
        self.kind = kind
        self.group = group
        self.builtin: dict[str, E] = {e.name: e for e in builtin}
        self._coerce = coerce
        self._installed: dict[str, E] | None = None
        self._runtime: dict[str, E] = {}
        self._dists: dict[str, Distribution] = {}
        self._problems: dict[str, str] = {}  # name -> the line that says why an installed entry is not used
        self._aliases: dict[str, str] = {}  # entry-point name -> the declared name, where they differ
        self._warned: set[str] = set()
        # DIST:NAME -> the installed entries of that qualified name (two: a distribution declaring a name twice)
        self._qualified: dict[str, list[E]] = {}
        self._shadowed: dict[str, E] = {}  # DIST:NAME -> the entry, renamed, of those not used by their plain name
        self._clashes: dict[str, list[E]] = {}  # a name two installed entries declare -> those entries
        _ALL.append(self)

    # ----- reading -------------------------------------------------------------------------------
    def entries(self) -> dict[str, E]:
        """Every entry by name: built in, installed, those not used by their plain name under their qualified
        names, then registered at run time (which replace)."""
        installed = self._load()
        return {**self.builtin, **installed, **self._shadowed, **self._runtime}

    def get(self, name: str) -> E | None:
        """The entry ``name`` or, for a qualified name (``DIST:NAME``), that distribution's entry renamed to it
        (None: unknown, or declared by two plugins); the first lookup of a name whose plugin is not used (a
        built-in's name) logs the line that says so."""
        found = self.entries().get(name)
        if found is None:
            found = self._qualified_entry(name)
        if found is not None and name in self._problems and name not in self._warned:
            self._warned.add(name)
            log.warning("%s", self._problems[name])
        return found

    def unknown(self, name: str) -> str:
        """The one line for a name :meth:`get` does not find: for a name two plugins declare, the line naming both;
        else the names known, and the declared name of an entry point so called."""
        if name in self._clashes and name not in self._runtime:
            return self._problems[name]
        alias = self._aliases.get(name)
        hint = f" (the entry point {name!r} declares the {self.kind} {alias!r})" if alias else ""
        problem = f" ({self._problems[name]})" if name in self._problems else ""
        known = self.entries()
        return f"unknown {self.kind} {name!r}{hint}{problem}{did_you_mean(name, known)}; choose one of {', '.join(known)}"

    def split_qualified(self, text: str) -> tuple[str, str] | None:
        """(distribution, rest) when ``text`` starts with ``DIST:`` for a distribution that provides entries here
        (normalised, :func:`canonical_distribution`), else None."""
        dist, sep, rest = text.partition(QUALIFIER)
        if not sep:
            return None
        self._load()
        dist = canonical_distribution(dist.strip())
        prefix = dist + QUALIFIER
        return (dist, rest) if any(q.startswith(prefix) for q in self._qualified) else None

    def of_distribution(self, dist: str) -> list[E]:
        """The installed entries of distribution ``dist``, each renamed to its qualified name (one declared twice
        there is left out: it has no name of its own)."""
        self._load()
        prefix = canonical_distribution(dist) + QUALIFIER
        return [_renamed(same[0], q) for q, same in self._qualified.items() if q.startswith(prefix) and len(same) == 1]

    def clashes(self) -> dict[str, list[E]]:
        """The names two (or more) installed entries declare, with those entries (none is used by that name)."""
        self._load()
        return {name: found for name, found in self._clashes.items() if name not in self._runtime}

    def _qualified_entry(self, name: str) -> E | None:
        split = self.split_qualified(name)
        if split is None:
            return None
        key = qualified_name(split[0], split[1].strip())
        found = self._qualified.get(key, [])
        return _renamed(found[0], key) if len(found) == 1 else None

    def problems(self) -> list[str]:
        """One line per installed entry that is not used (a clash of names, a failed import, a refused factory)."""
        self._load()
        return list(self._problems.values())

    def distribution(self, name: str) -> Distribution | None:
        """The distribution (name, version) that provides entry ``name``, a qualified name too (None: a built-in,
        or not found)."""
        if name in self._runtime:
            return module_distribution(self._runtime[name].factory)
        self._load()
        found = self._dists.get(name)
        if found is None and name not in self.builtin:
            split = self.split_qualified(name)
            found = self._dists.get(qualified_name(split[0], split[1].strip())) if split is not None else None
        return found

    def notes(self, name: str) -> list[str]:
        """The listing's lines about entry ``name``: the distribution that provides it, what is missing to run it."""
        lines = []
        dist = self.distribution(name)
        if dist is not None:
            lines.append(f"  from {dist[0]} {dist[1]}")
        entry = self.entries().get(name)
        gone = missing_modules(entry) if entry is not None else None
        if gone is not None:
            lines.append(f"  not available here: {gone}")
        return lines

    # ----- run-time registrations ------------------------------------------------------------------
    def register(self, entry: E) -> E:
        self._runtime[entry.name] = entry
        return entry

    def runtime(self) -> list[E]:
        """The entries registered at run time, for worker processes (picklable when their parts are importable)."""
        return list(self._runtime.values())

    def install(self, entries: Iterable[E]) -> None:
        """Repeat another process's run-time registrations here (a worker's initializer, a Ray task)."""
        for entry in entries:
            self.register(entry)

    # ----- installed plugins ---------------------------------------------------------------------
    def rescan(self) -> None:
        """Read the entry points again (a test that put a plugin on ``sys.path``, or changed its version)."""
        self._installed = None
        importlib.invalidate_caches()  # importlib.metadata keeps the listing of each folder of sys.path
        _packages_distributions.cache_clear()

    def _load(self) -> dict[str, E]:
        if self._installed is not None:
            return self._installed
        self._installed, self._problems, self._aliases, self._dists = {}, {}, {}, {}
        self._qualified, self._shadowed, self._clashes = {}, {}, {}
        offers: dict[str, list[tuple[E, Distribution | None, str]]] = {}  # declared name -> (entry, dist, entry point)
        eps = sorted(importlib.metadata.entry_points(group=self.group),
                     key=lambda ep: ((ep.dist.name if ep.dist else ""), ep.name))
        for ep in eps:
            dist = (ep.dist.name, ep.dist.version) if ep.dist is not None else None
            where = f"{ep.name} = {ep.value}" + (f" of {dist[0]} {dist[1]}" if dist else "")
            try:
                entry = self._coerce(ep.name, ep.load())
            except Refused as exc:
                self._refuse(ep.name, f"{self.kind} plugin {where}: {exc}")
                continue
            except Exception as exc:  # a plugin that fails to import must not break the rest
                self._refuse(ep.name, f"{self.kind} plugin {where} cannot be loaded: {type(exc).__name__}: {exc}")
                continue
            if entry.name != ep.name:
                self._aliases[ep.name] = entry.name
            offers.setdefault(entry.name, []).append((entry, dist, f"{ep.name} = {ep.value}"))
            if dist is not None:
                key = qualified_name(dist[0], entry.name)
                self._qualified.setdefault(key, []).append(entry)
                self._dists[key] = dist
        for name, found in offers.items():
            if name in self.builtin:
                for _, dist, point in found:
                    where, other = (f"{point} of {dist[0]} {dist[1]}", f", or choose it as {qualified_name(dist[0], name)}"
                                    ) if dist is not None else (point, "")
                    self._refuse(name, f"{self.kind} plugin {where} is named {name!r} like a built-in; it is not used "
                                       f"by that name (rename it in its declaration{other})")
            elif len(found) > 1:
                self._clashes[name] = [entry for entry, _, _ in found]
                self._refuse(name, self._clash_line(name, found))
            else:
                entry, dist, _ = found[0]
                self._installed[name] = entry
                if dist is not None:
                    self._dists[name] = dist
        for key, same in self._qualified.items():
            if key.partition(QUALIFIER)[2] not in self._installed and len(same) == 1:
                self._shadowed[key] = _renamed(same[0], key)
        return self._installed

    def _clash_line(self, name: str, found: list[tuple[E, Distribution | None, str]]) -> str:
        """The one line for a name several installed entries declare: each of them, and the two ways out."""
        each = " and ".join(f"{dist[0]} {dist[1]} ({point})" if dist is not None else point for _, dist, point in found)
        choices = sorted({qualified_name(d[0], name) for _, d, _ in found
                          if d is not None and len(self._qualified.get(qualified_name(d[0], name), [])) == 1})
        choose = f", or choose one by its qualified name: {' or '.join(choices)}" if choices else ""
        neither = "neither is" if len(found) == 2 else "none is"
        return (f"{len(found)} plugins declare the {self.kind} {name!r}: {each}; {neither} used by that name (installing "
                f"a package never swaps a plugin silently): uninstall one{choose}")

    def _refuse(self, name: str, line: str) -> None:
        self._problems[name] = line if name not in self._problems else f"{self._problems[name]}; {line}"
        log.debug("%s", line)


_ALL: list[Registry[Any]] = []


def _renamed(entry: E, name: str) -> E:
    """A declaration (a frozen dataclass) under another name: a plugin chosen by its qualified name."""
    return typing.cast(E, dataclasses.replace(typing.cast(Any, entry), name=name))


def module_distribution(factory: str | Callable[..., Any]) -> Distribution | None:
    """The installed distribution (name, version) whose top-level package holds ``factory``'s module."""
    module = factory.partition(":")[0] if isinstance(factory, str) else getattr(factory, "__module__", "") or ""
    top = module.partition(".")[0]
    if not top or top == "causalplan":
        return None
    names = _packages_distributions().get(top)
    if not names:
        return None
    try:
        return names[0], importlib.metadata.version(names[0])
    except importlib.metadata.PackageNotFoundError:
        return None


@functools.cache
def _packages_distributions() -> Mapping[str, list[str]]:
    return importlib.metadata.packages_distributions()


#: Python files of an editable plugin's package the source digest reads at most (a plugin is a small package).
MAX_SOURCE_FILES = 2000


def plugin_key(dist: Distribution, factory: str | Callable[..., Any]) -> dict[str, str]:
    """What the response cache keys a plugin backend's answers on: its distribution's name and version and, for an
    editable install (``pip install -e``, whose code changes without a new version), ``source_sha256``, a digest
    of the Python files of its factory's top-level package. Built-in backends have none (their keys never change)."""
    out = {"name": dist[0], "version": dist[1]}
    if _editable(dist[0]):
        module = factory.partition(":")[0] if isinstance(factory, str) else getattr(factory, "__module__", "") or ""
        digest = _package_digest(module.partition(".")[0])
        if digest is not None:
            out["source_sha256"] = digest
    return out


def _editable(dist: str) -> bool:
    """Whether distribution ``dist`` was installed editable (its ``direct_url.json``, PEP 610, says so)."""
    try:
        text = importlib.metadata.distribution(dist).read_text("direct_url.json")
        info = json.loads(text) if text else None
    except (importlib.metadata.PackageNotFoundError, ValueError, OSError):
        return False
    dir_info = info.get("dir_info") if isinstance(info, dict) else None
    return isinstance(dir_info, dict) and dir_info.get("editable") is True


def _package_digest(top: str) -> str | None:
    """SHA-256 over the relative paths and contents of the ``.py`` files of package (or module) ``top``."""
    try:
        spec = importlib.util.find_spec(top) if top else None
    except (ImportError, ValueError):
        return None
    if spec is None:
        return None
    roots = [Path(p) for p in spec.submodule_search_locations or ()]
    if roots:
        files = sorted({(str(f.relative_to(root)), f) for root in roots for f in root.rglob("*.py")
                        if "__pycache__" not in f.parts})[:MAX_SOURCE_FILES]
    elif spec.origin and spec.origin.endswith(".py"):
        files = [(Path(spec.origin).name, Path(spec.origin))]
    else:
        return None
    h = hashlib.sha256()
    for rel, path in files:
        try:
            h.update(f"{rel}\0{file_digest(path)}\n".encode())
        except OSError:
            continue
    return h.hexdigest()


@contextlib.contextmanager
def registries_restored() -> Iterator[None]:
    """Within this block, run-time registrations and re-read entry points do not outlive it (tests)."""
    saved = [(r, dict(r._runtime), r._installed, dict(r._problems), dict(r._aliases), dict(r._dists), set(r._warned),
              dict(r._qualified), dict(r._shadowed), dict(r._clashes)) for r in _ALL]
    try:
        yield
    finally:
        for r, runtime, installed, problems, aliases, dists, warned, qualified, shadowed, clashes in saved:
            r._runtime, r._installed, r._problems, r._aliases, r._dists, r._warned = (
                runtime, installed, problems, aliases, dists, warned)
            r._qualified, r._shadowed, r._clashes = qualified, shadowed, clashes


@contextlib.contextmanager
def builtins_only() -> Iterator[None]:
    """Within this block, every registry holds its built-in entries only (tests of the built-ins'
    listings and the docs' reference tables, which must not depend on what else is installed)."""
    with registries_restored():
        for r in _ALL:
            r._installed, r._runtime, r._problems, r._aliases = {}, {}, {}, {}
            r._qualified, r._shadowed, r._clashes, r._dists = {}, {}, {}, {}
        yield
