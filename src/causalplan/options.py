"""Declared options: the base of every planner's and LLM backend's options model.

An options model is a frozen pydantic model whose fields are the options: name, type,
range (``ge``/``le``/``gt``…, ``Literal`` choices), default and a one-line ``description``.
:meth:`Options.validated` is the one place option values are checked: every entry point
(``make_planner``, the CLI flags and ``-o key=value``, experiment-config ``options:``) goes
through it, and a bad value becomes one :class:`~causalplan.errors.ConfigError` line naming
the owner, the option, the value and what is allowed::

    planner greedy: option alpha=2.0: must be a number between 0 and 1

This module imports only pydantic (and the limits): checking a config never loads a model or a planner.
"""

from __future__ import annotations

import types
import typing
from collections.abc import Mapping
from typing import Any, ClassVar, Literal, Self

import annotated_types
from pydantic import BaseModel, ConfigDict, ValidationError, model_validator
from pydantic.fields import FieldInfo

from causalplan.errors import ConfigError
from causalplan.limits import MAX_INT

#: ``json_schema_extra`` key that overrides the generated "allowed values" text of a field.
ALLOWED = "allowed"
#: ``json_schema_extra`` key marking an option that says how the work is done, not what it computes
#: (retries, time budgets, the response cache): an experiment's config hash leaves it out, so a run
#: stopped by its budget resumes on the same store with a larger one.
OPERATIONAL = "operational"
#: ``json_schema_extra`` key giving an LLM backend's option a flag of its own on the command line
#: (``--base-url URL`` for ``-o base_url=URL``): the commands that take ``--llm`` read the flags from
#: the backends' declarations (:func:`~causalplan.llm.backends.registry.backend_flags`).
FLAG = "flag"


def operational_fields(model: type[BaseModel]) -> set[str]:
    """The options of ``model`` declared :data:`OPERATIONAL`."""
    return {name for name, f in model.model_fields.items()
            if isinstance(f.json_schema_extra, dict) and f.json_schema_extra.get(OPERATIONAL)}


class Options(BaseModel):
    """Base of the options models. ``validated(owner, values)`` raises one-line ConfigErrors.

    Beyond pydantic's checks, a value must have its option's kind (:func:`kind_error`): ``true`` is not
    the number 1, ``1`` or ``"yes"`` not true, ``"0.5"`` not a number; and an integer is at most
    :data:`~causalplan.limits.MAX_INT` (2^63 − 1: what SQLite stores and numba's int64 holds)."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False, arbitrary_types_allowed=True)

    #: Options taken out of the declaration: name -> (the value every run now has, what to do instead).
    #: Given at that value, one is accepted and dropped (a config that wrote it keeps its hash and its
    #: store); at any other value it is refused in one line with the advice. The response cache keys on
    #: it at that value (:meth:`~causalplan.llm.backends.registry.ResolvedBackend.cache_options`).
    retired: ClassVar[Mapping[str, tuple[Any, str]]] = {}

    @model_validator(mode="before")
    @classmethod
    def _retired(cls, values: Any) -> Any:
        if not cls.retired or not isinstance(values, Mapping) or not any(k in cls.retired for k in values):
            return values
        for name, value in values.items():
            if name in cls.retired and not _same(value, cls.retired[name][0]):
                raise ValueError(f"option {name}={show(value)} is no longer taken: {cls.retired[name][1]}")
        return {k: v for k, v in values.items() if k not in cls.retired}

    @classmethod
    def validated(cls, owner: str, values: Mapping[str, Any]) -> Self:
        """The options ``values`` set, checked against the declaration (``owner`` names who takes them)."""
        for name, value in values.items():
            info = cls.model_fields.get(name)
            problem = kind_error(info.annotation, value) if info is not None else None
            if problem is not None and info is not None:
                raise ConfigError(f"{owner}: option {name}={show(value)}: must be {allowed(info)}{problem}")
        try:
            return cls.model_validate(dict(values), context={"owner": owner})
        except ValidationError as exc:
            raise option_error(owner, cls, exc, values) from None

    def given(self) -> dict[str, Any]:
        """The options that were set explicitly (declared ones and, where allowed, extras)."""
        out = {k: getattr(self, k) for k in type(self).model_fields if k in self.model_fields_set}
        out.update(self.model_extra or {})
        return out


def option_kinds(annotation: Any) -> set[Any]:
    """The plain types an annotation accepts (``int | None`` → {int, None}; a Literal → its values' types)."""
    origin = typing.get_origin(annotation)
    if origin is typing.Annotated:
        return option_kinds(typing.get_args(annotation)[0])
    if origin in (typing.Union, types.UnionType):
        return set().union(*(option_kinds(a) for a in typing.get_args(annotation)))
    if origin is Literal:
        return {type(v) for v in typing.get_args(annotation)}
    return {annotation}


def kind_error(annotation: Any, value: Any) -> str | None:
    """Why ``value`` is not of the kind the option declares (None: it is, or pydantic decides), as the
    end of "must be …": pydantic's lax mode would turn ``true`` into 1, ``1`` into true, ``"2"`` into 2."""
    kinds = option_kinds(annotation)
    if value is None or Any in kinds or str in kinds:
        return None
    numeric = kinds & {int, float}
    if type(value).__name__ == "bool_":  # numpy's bool: a yes/no like bool
        value = bool(value)
    if isinstance(value, bool):
        return None if bool in kinds else " (true / false is not a number)" if numeric else None
    if bool in kinds and not numeric and not isinstance(value, bool):
        return " (not 1, 0 or a word)"
    if numeric and isinstance(value, str | bytes):
        return " (a number, not text)"
    if int in kinds and float not in kinds and isinstance(value, int) and not -MAX_INT - 1 <= value <= MAX_INT:
        return f" (at most {MAX_INT:,})"
    return None


class OpenOptions(Options):
    """No options model given: a planner declaration with this default reads its options from its
    factory's signature (:func:`causalplan.plugins.signature_options`); nothing is ever validated by it."""

    model_config = ConfigDict(extra="allow")


def _same(value: Any, kept: Any) -> bool:
    """Whether ``value`` is ``kept`` of the same kind (``0`` is not ``false``)."""
    return type(value) is type(kept) and value == kept


def show(value: Any) -> str:
    """A value as an error message shows it: ``2.0``, ``'high'``, cut at 60 characters."""
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def option_error(owner: str, model: type[Options], exc: ValidationError, values: Mapping[str, Any]) -> ConfigError:
    """The first problem of ``exc`` as one line: owner, option, value, what is allowed."""
    err = exc.errors()[0]
    loc = err.get("loc") or ()
    name = str(loc[0]) if loc else ""
    value = values.get(name, err.get("input"))
    fields = model.model_fields
    if err["type"] == "extra_forbidden":
        known = ", ".join(fields) if fields else "none"
        return ConfigError(f"{owner}: unknown option {name}={show(value)}; its options: {known}")
    if err["type"] == "missing":
        return ConfigError(f"{owner}: option {name} is required ({allowed(fields[name])})")
    if name in fields:
        if err["type"] in ("value_error", "assertion_error"):
            reason = str(err["msg"]).removeprefix("Value error, ").removeprefix("Assertion failed, ")
        else:
            reason = f"must be {allowed(fields[name])}"
        return ConfigError(f"{owner}: option {name}={show(value)}: {reason}")
    return ConfigError(f"{owner}: {str(err['msg']).removeprefix('Value error, ')}")


# ----- what a field allows, in words ---------------------------------------------------------------
def allowed(info: FieldInfo) -> str:
    """What a field allows: ``a number between 0 and 1``, ``one of 'hcm', 'none'``, ``an integer, at least 1 or null``."""
    extra = info.json_schema_extra
    if isinstance(extra, dict) and ALLOWED in extra:
        return str(extra[ALLOWED])
    return _describe(info.annotation, list(info.metadata))


def _describe(annotation: Any, metadata: list[Any]) -> str:
    origin = typing.get_origin(annotation)
    if origin is typing.Annotated:
        base, *more = typing.get_args(annotation)
        return _describe(base, metadata + [m for x in more for m in (x.metadata if isinstance(x, FieldInfo) else [x])])
    if origin in (typing.Union, types.UnionType):
        args = typing.get_args(annotation)
        parts = [_describe(a, metadata) for a in args if a is not type(None)]
        if type(None) in args:
            parts.append("null")
        return " or ".join(parts)
    if origin is Literal:
        choices = ", ".join(repr(c) for c in typing.get_args(annotation))
        return f"one of {choices}" if len(typing.get_args(annotation)) > 1 else choices
    if annotation is bool:
        return "true or false"
    if annotation is int:
        return "an integer" + _range(metadata)
    if annotation is float:
        return "a number" + _range(metadata)
    if annotation is str:
        return "a string"
    return getattr(annotation, "__name__", str(annotation))


def option_bounds(metadata: list[Any]) -> dict[str, Any]:
    """The range a field's metadata sets: ``{"ge": 0, "le": 1}`` (any of ``ge``, ``gt``, ``le``, ``lt``)."""
    bounds: dict[str, Any] = {}
    for m in metadata:
        for kind in ("ge", "gt", "le", "lt"):
            if isinstance(m, getattr(annotated_types, kind.capitalize())):
                bounds[kind] = getattr(m, kind)
    return bounds


def _range(metadata: list[Any]) -> str:
    bounds = option_bounds(metadata)
    low = ("ge", bounds["ge"]) if "ge" in bounds else ("gt", bounds["gt"]) if "gt" in bounds else None
    high = ("le", bounds["le"]) if "le" in bounds else ("lt", bounds["lt"]) if "lt" in bounds else None
    if low and high and low[0] == "ge" and high[0] == "le":
        return f" between {_bound(low[1])} and {_bound(high[1])}"
    signs = {"ge": "≥", "gt": ">", "le": "≤", "lt": "<"}
    parts = [f"{signs[b[0]]} {_bound(b[1])}" for b in (low, high) if b is not None]
    return (" " + " and ".join(parts)) if parts else ""


def _bound(value: Any) -> str:
    """A range bound as people write it: ``1``, ``0.5``, ``1,048,576`` (not ``1.04858e+06``)."""
    return f"{value:,}" if isinstance(value, int) else f"{value:g}"


def default_text(info: FieldInfo) -> str:
    """A field's default as the listings show it (``None`` → ``-``; a required field → ``required``)."""
    if info.is_required():
        return "required"
    return "-" if info.default is None else str(info.default).lower() if isinstance(info.default, bool) else str(info.default)


def describe_options(model: type[Options]) -> list[tuple[str, str, str, str]]:
    """(name, allowed values, default, description) for every declared option, in declaration order."""
    return [(name, allowed(f), default_text(f), f.description or "") for name, f in model.model_fields.items()]


def options_text(model: type[Options], indent: str = "  ") -> list[str]:
    """The lines ``causalplan planners`` / ``backends`` print for a model's options (aligned columns)."""
    rows = describe_options(model)
    if model is OpenOptions or issubclass(model, OpenOptions):
        return [f"{indent}options: not declared (any keyword the factory takes)"]
    if not rows:
        return [f"{indent}options: none"]
    widths = [max(len(r[i]) for r in rows) for i in range(3)]
    return [f"{indent}{n:<{widths[0]}}  {k:<{widths[1]}}  default {d:<{widths[2]}}  {desc}".rstrip() for n, k, d, desc in rows]
