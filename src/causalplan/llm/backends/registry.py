"""LLM backends by spec string (what ``--llm`` and the planner option ``llm`` take).

Each backend declares, in its :class:`~causalplan.llm.backends.info.BackendInfo`, the spec forms it answers
to, its options (an :class:`~causalplan.options.Options` model), how to build it and how the local executor
should run planners that use it (``process`` for in-process models, ``thread`` for HTTP endpoints). The
built-in declarations are in :mod:`causalplan.llm.backends.builtin`; they, installed plugins (entry-point
group ``causalplan.llm_backends``: an entry point names a ``BackendInfo``) and run-time registrations
(:func:`register_backend`) live in one :class:`~causalplan.plugins.Registry` (:data:`BACKENDS`), by declared
name. See ``docs/plugins.md``.

A spec is matched against every form of every backend; the form with the longest literal
part wins, so ``openai:model.gguf`` is an OpenAI model, not a GGUF file. A placeholder of a
form (``openai:MODEL``) sets the backend option the form names (``model``).

Nothing here imports llama-cpp-python or the openai SDK: a backend is built only by
:func:`resolve_backend`.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, Literal

from causalplan.digest import file_digest
from causalplan.errors import ConfigError, did_you_mean
from causalplan.options import FLAG, Options, describe_options, operational_fields, options_text, show
from causalplan.plugins import QUALIFIER, Refused, Registry, plugin_key

from .base import LLMBackend, as_backend

# The declarations, re-exported: a plugin or a test reads them from here as before they had their own modules.
from .builtin import BUILTIN, EmbeddedOptions, OpenAIOptions, ScriptedOptions
from .info import BackendInfo, SpecForm

__all__ = [
    "BACKENDS", "BACKEND_SPECS", "BUILTIN", "DEFAULT_SPEC", "ENTRY_POINT_GROUP", "BackendInfo", "EmbeddedOptions",
    "OpenAIOptions", "ResolvedBackend", "ScriptedOptions", "SpecForm", "backend_flags", "backend_options", "backends",
    "concurrency_of", "markdown_table", "match_spec", "register_backend", "resolve_backend", "resolve_spec",
    "runtime_backends", "spec_files", "spec_forms", "text_listing", "with_spec_files",
]

DEFAULT_SPEC = "smollm2"
ENTRY_POINT_GROUP = "causalplan.llm_backends"


def _coerce(entry_point: str, loaded: Any) -> BackendInfo:
    if not isinstance(loaded, BackendInfo):
        raise Refused(f"names a {type(loaded).__name__}, not a BackendInfo (a backend declares its spec forms and "
                      "options: BackendInfo(name, description, forms, options, factory), see docs/plugins.md)")
    return loaded


#: The LLM backends: built in, installed (entry points) and registered at run time.
BACKENDS: Registry[BackendInfo] = Registry("LLM backend", ENTRY_POINT_GROUP, BUILTIN, _coerce)


def register_backend(info: BackendInfo) -> None:
    """Add (or replace) a backend at run time; the local executor hands it to its worker processes."""
    BACKENDS.register(info)


def runtime_backends() -> list[BackendInfo]:
    """The backends added with :func:`register_backend` (picklable when their parts are importable)."""
    return BACKENDS.runtime()


def backends() -> dict[str, BackendInfo]:
    """Every backend: built in, installed (entry points) and registered at run time."""
    return BACKENDS.entries()


def spec_forms() -> list[str]:
    return [f.form for b in backends().values() for f in b.forms]


#: The built-in spec forms (for messages and docs).
BACKEND_SPECS = tuple(f.form for b in BUILTIN for f in b.forms)


def _best_form(spec: str) -> tuple[BackendInfo, SpecForm, dict[str, str], str]:
    """The backend and form a spec names, the options the form sets and the text it matched. ``DIST:SPEC`` (a
    distribution that provides backends) matches SPEC against that distribution's backends only, the backend
    renamed to its qualified name; a spec that a backend two plugins declare would match best is refused with
    the line naming both (neither is used)."""
    text = spec.strip()
    qualified = BACKENDS.split_qualified(text)
    if qualified is not None:
        rest = qualified[1].strip()
        found = _best_of([(info, None) for info in BACKENDS.of_distribution(qualified[0])], rest)
        if found is not None:
            return found[1], found[2], found[3], rest
    pool: list[tuple[BackendInfo, str | None]] = [
        (info, None) for name, info in backends().items() if BACKENDS.split_qualified(name) is None]
    pool += [(info, name) for name, clashing in BACKENDS.clashes().items() for info in clashing]
    best = _best_of(pool, text)
    if best is None:
        raise ConfigError(f"unknown LLM spec {spec!r}{did_you_mean(spec, spec_forms())}; use one of: {', '.join(spec_forms())}")
    if best[4] is not None:
        raise ConfigError(f"LLM spec {spec!r}: {BACKENDS.unknown(best[4])}")
    BACKENDS.get(best[1].name)  # a plugin of this name that is not used: said once, at use
    return best[1], best[2], best[3], text


def _best_of(pool: list[tuple[BackendInfo, str | None]], text: str
             ) -> tuple[int, BackendInfo, SpecForm, dict[str, str], str | None] | None:
    """The form of ``pool`` with the longest literal part that matches ``text`` (and the name it clashes on)."""
    best: tuple[int, BackendInfo, SpecForm, dict[str, str], str | None] | None = None
    for info, clash in pool:
        for form in info.forms:
            found = form.match(text)
            if found is not None and (best is None or form.literal_length > best[0]):
                best = (form.literal_length, info, form, found, clash)
    return best


def match_spec(spec: str) -> tuple[BackendInfo, dict[str, str]]:
    """The backend a spec names and the options the spec sets; ConfigError if none matches."""
    info, _, found, _ = _best_form(spec)
    return info, found


def spec_files(spec: str) -> dict[str, str]:
    """{option: path} for the options the spec sets that its backend declares as files (``scripted:FILE``)."""
    info, found = match_spec(spec)
    return {k: v for k, v in found.items() if k in info.files}


def with_spec_files(spec: str, change: Callable[[str], str]) -> str:
    """``spec`` with each file it names (:func:`spec_files`) replaced by ``change(path)``."""
    info, form, _, matched = _best_form(spec)
    text = spec.strip()
    head, text = text[: len(text) - len(matched)], matched  # DIST: of a qualified spec, kept as it is
    m = re.fullmatch(form.regex, text, flags=re.IGNORECASE | re.DOTALL)
    assert m is not None
    spans = sorted((m.span(k), v) for k, v in m.groupdict().items() if v is not None and k in info.files)
    for (start, end), value in reversed(spans):
        text = text[:start] + change(value) + text[end:]
    return head + text


def backend_options(spec: str, options: Mapping[str, Any], owner: str = "") -> tuple[BackendInfo, Options]:
    """Validate the options of the backend ``spec`` names (the spec's own values included)."""
    info, from_spec = match_spec(spec)
    who = f"{owner} (LLM backend {info.name})" if owner else f"LLM backend {info.name}"
    for key, value in options.items():
        if key in from_spec and value != from_spec[key]:
            raise ConfigError(f"{who}: option {key}={show(value)} contradicts the spec {spec!r}")
    return info, info.options.validated(who, {**options, **from_spec})


@dataclass(frozen=True)
class ResolvedBackend:
    """A backend built from a spec with its declared options (``info`` None: a backend object from Python)."""

    backend: LLMBackend
    info: BackendInfo | None = None
    options: Options | None = None

    def declared_options(self) -> dict[str, Any]:
        """Every declared option's value (defaults included): what the planner stores in its settings."""
        if self.options is None:
            return {}
        return {k: getattr(self.options, k) for k in type(self.options).model_fields}

    def cache_options(self) -> dict[str, Any]:
        """What of the options the response cache keys on: every declared option that is not
        :data:`~causalplan.options.OPERATIONAL`, and for an option naming a file (``files``) the digest
        of its content instead of its path (another file under the same name is another key)."""
        if self.options is None or self.info is None:
            return {}
        # a retired option at the value every run now has: the keys of earlier runs' answers stay the same
        out: dict[str, Any] = {name: value for name, (value, _) in type(self.options).retired.items()}
        for name in sorted(set(type(self.options).model_fields) - operational_fields(type(self.options))):
            value = getattr(self.options, name)
            if name in self.info.files and isinstance(value, str):
                try:
                    value = {"sha256": file_digest(value)}
                except OSError as exc:
                    raise ConfigError(f"LLM backend {self.info.name}: option {name}: cannot read {value} ({exc})") from None
            out[name] = _jsonable(value)
        return out


    def cache_plugin(self) -> dict[str, str] | None:
        """The plugin that provides the backend, as the response cache keys on it (:func:`~causalplan.plugins.plugin_key`:
        its distribution's name and version); None for a built-in backend or a backend object."""
        dist = BACKENDS.distribution(self.info.name) if self.info is not None else None
        return plugin_key(dist, self.info.factory) if dist is not None and self.info is not None else None


def _jsonable(value: Any) -> Any:
    """A value as the cache key's canonical JSON holds it (anything else by its repr)."""
    if value is None or isinstance(value, bool | int | float | str):
        return value
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    return repr(value)


def resolve_spec(spec: str | object | None = None, owner: str = "", **options: Any) -> ResolvedBackend:
    """The backend a spec string names, built with its options (checked against its declaration);
    a backend object is taken as it is (:func:`~causalplan.llm.backends.base.as_backend`)."""
    if spec is not None and not isinstance(spec, str):
        if options:
            raise ConfigError(f"backend options {', '.join(options)} need an LLM spec, not a backend object")
        return ResolvedBackend(as_backend(spec))
    info, validated = backend_options(spec or DEFAULT_SPEC, {k: v for k, v in options.items() if v is not None}, owner)
    return ResolvedBackend(as_backend(info.build(validated)), info, validated)


def resolve_backend(spec: str | object | None = None, **options: Any) -> LLMBackend:
    """The backend a spec string names, built with its options (a backend object is returned as is,
    adapted to the full protocol if it does not subclass :class:`~causalplan.llm.backends.base.Backend`)."""
    return resolve_spec(spec, **options).backend


def concurrency_of(spec: str | object, options: Mapping[str, Any] | None = None) -> Literal["process", "thread"]:
    """How the local executor runs a planner using this backend with these backend options
    (a backend object: in-process)."""
    if not isinstance(spec, str):
        return "process"
    info = match_spec(spec)[0]
    if callable(info.concurrency):
        return info.concurrency(backend_options(spec, options or {})[1])
    return info.concurrency


def backend_flags() -> dict[str, tuple[str, str]]:
    """``{flag: (option, help)}`` of the backend options that declare a command-line flag (:data:`~causalplan.options.FLAG`)."""
    out: dict[str, tuple[str, str]] = {}
    for info in backends().values():
        for name, field in info.options.model_fields.items():
            extra = field.json_schema_extra
            flag = extra.get(FLAG) if isinstance(extra, dict) else None
            if isinstance(flag, str) and flag not in out:
                out[flag] = (name, f"{field.description or name} (LLM backend {info.name}; -o {name}=…)")
    return out


# ----- listings ---------------------------------------------------------------------------------
def text_listing(names: list[str] | None = None) -> str:
    """What ``causalplan backends`` prints: each backend, its spec forms, and its options."""
    chosen: dict[str, BackendInfo] = {}
    for name in names or []:
        found = BACKENDS.get(name)
        if found is None:
            raise ConfigError(BACKENDS.unknown(name))
        chosen[name] = found
    out = []
    for name, info in (chosen or backends()).items():
        runs = (
            "in a thread (HTTP)" if info.concurrency == "thread"
            else "in threads of one process with batch, else in a process" if callable(info.concurrency) else "in a process"
        )
        qualified = BACKENDS.split_qualified(name)
        head = f"{qualified[0]}{QUALIFIER}" if qualified is not None else ""  # a qualified name: DIST:SPEC
        out += [f"{name} — {info.description}", f"  --llm {' | '.join(head + f.form for f in info.forms)}; runs {runs}"]
        out += [*BACKENDS.notes(name), *options_text(info.options), ""]
    return "\n".join(out)


def markdown_table() -> str:
    """The backend table of the reference page (reference/backends.md): the built-in backends' spec forms,
    what each is, its options."""
    lines = ["| spec | backend | options (default) |", "|---|---|---|"]
    for info in BUILTIN:
        forms = ", ".join(f"`{f.form}`" for f in info.forms)
        opts = "; ".join(f"`{n}` ({d}): {desc.rstrip('.')}" for n, _, d, desc in describe_options(info.options))
        lines.append(f"| {forms} | **{info.name}**: {info.description} | {opts} |")
    return "\n".join(lines) + "\n"
