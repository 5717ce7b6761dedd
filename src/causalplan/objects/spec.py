"""The object file format (docs/design.md#object-file), validated with pydantic.

One YAML file per object::

    name: wall_lamp
    display_name: wall lamp
    function: Provide elevated and directed light
    parts:
      Backplate: {function: Support elevation and stability, aliases: [backplate]}
      ...
    assembly:
      connections: [[Backplate, Lamp_body], ...]        # ground truth
      causal_model: [[Backplate, Lamp_body], ...]       # expert HCM
      causal_models: {other_name: [[...], ...]}         # optional further models
    troubleshooting:
      problem: No light is being produced
      faults: [Lightbulb, [Cord, Lightbulb], Cord]      # a lone name = the part itself
      causal_model: [Cord, Lightbulb, [Cord, Lightbulb]]
      causal_models: {...}

Part references may use a part's canonical name, any alias, in any case.

Limits (``causalplan.limits``): at most 64 parts, 32 aliases a part, 2,080 entries in an edge
list and 256 further causal models per task; names (object, part, alias, causal model, display
name) are 1–64 characters without control characters, surrounding spaces or the separators of
a pair label (``- , | + –``); texts (functions, the problem) are one line of at most 2,000
characters; the file itself is UTF-8, at most 1 MiB, without duplicate keys.
"""

from __future__ import annotations

import unicodedata
from typing import Annotated, Any

from pydantic import AfterValidator, BaseModel, ConfigDict, Field, PlainValidator, field_validator

from causalplan.limits import (
    BIDI_CONTROLS,
    MAX_ALIASES,
    MAX_CAUSAL_MODELS,
    MAX_ENTRIES,
    MAX_NAME_CHARS,
    MAX_PARTS,
    MAX_TEXT_CHARS,
    check_name,
    has_control_chars,
    name_problem,
)

#: Characters that separate the two parts of a pair label (``Cord-Lightbulb``, ``cord,lightbulb``).
PAIR_SEPARATORS = "-,|+–"


def _check_name(value: str) -> str:
    if not value.strip():
        raise ValueError("a name cannot be empty")
    if has_control_chars(value):
        raise ValueError("a name cannot contain newlines or other control characters")
    value = check_name(value)  # no format, bidi, surrogate, private-use or unassigned characters; NFC
    if len(value) > MAX_NAME_CHARS:
        raise ValueError(f"a name is at most {MAX_NAME_CHARS} characters, this one has {len(value):,}")
    if value.strip() != value:
        raise ValueError("a name cannot start or end with spaces")
    return value


def _check_part_name(value: str) -> str:
    _check_name(value)
    bad = sorted({c for c in value if c in PAIR_SEPARATORS})
    if bad:
        raise ValueError(f"a part name cannot contain {' '.join(repr(c) for c in bad)} (they separate pair labels); use '_'")
    return value


def _check_text(value: str) -> str:
    if len(value) > MAX_TEXT_CHARS:
        raise ValueError(f"a text is at most {MAX_TEXT_CHARS:,} characters, this one has {len(value):,}")
    if has_control_chars(value.strip()):
        raise ValueError("a text is one line, without control characters")
    bad = next((c for c in value if 0xD800 <= ord(c) <= 0xDFFF or c in BIDI_CONTROLS), None)
    if bad is not None:  # a lone surrogate cannot be printed or stored; a bidi control reorders the line
        kind = "a lone surrogate" if 0xD800 <= ord(bad) <= 0xDFFF else "a bidirectional control"
        raise ValueError(f"a text cannot contain U+{ord(bad):04X} ({kind})")
    return unicodedata.normalize("NFC", value.strip())


#: An object, display or causal-model name.
Name = Annotated[str, AfterValidator(_check_name)]
#: A part's name or alias.
PartName = Annotated[str, AfterValidator(_check_part_name)]
#: A one-line text: a function or the problem.
Text = Annotated[str, Field(min_length=1), AfterValidator(_check_text)]
def _check_entry(value: Any) -> str | list[str]:
    names = [value] if isinstance(value, str) else value
    if not isinstance(names, list) or not 1 <= len(names) <= 2 or not all(isinstance(n, str) for n in names):
        raise ValueError(f"an entry is a part name or a pair [a, b] of part names, got {_short(value)}")
    for n in names:
        if len(n) > MAX_NAME_CHARS:
            raise ValueError(f"a name is at most {MAX_NAME_CHARS} characters, this one has {len(n):,}")
        if (problem := name_problem(n)) is not None:  # it names no part (and could not be printed or stored)
            raise ValueError(problem)
    return value


def _check_pair(value: Any) -> list[str]:
    entry = _check_entry(value)
    if not isinstance(entry, list) or len(entry) != 2:
        raise ValueError(f"an entry here is a pair [a, b] of part names, got {_short(value)}")
    return entry


def _distinct_keys(value: Any, what: str) -> Any:
    """Keys of a mapping that are one name in Unicode NFC (``é`` composed and decomposed) are refused here,
    before the mapping of normalised names would keep only the last; names that differ in case only are
    refused where the names are resolved (:func:`~causalplan.objects.object_model.build_object`)."""
    if isinstance(value, dict):
        seen: dict[str, str] = {}
        for n in value:
            if not isinstance(n, str) or name_problem(n) is not None:
                continue  # refused with its own message
            key = unicodedata.normalize("NFC", n)
            if key in seen:
                raise ValueError(f"{what}s {seen[key][:MAX_NAME_CHARS]!r} and {n[:MAX_NAME_CHARS]!r} are the same name "
                                 "in Unicode NFC")
            seen[key] = n
    return value


def _short(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 80 else text[:80] + "…"


#: An entry of an edge list: ``[a, b]`` (a pair) or ``a`` (the part itself).
EntrySpec = Annotated[str | list[str], PlainValidator(_check_entry)]
EntryList = Annotated[list[EntrySpec], Field(max_length=MAX_ENTRIES)]
PairList = Annotated[list[Annotated[list[str], PlainValidator(_check_pair)]], Field(max_length=MAX_ENTRIES)]
ModelDict = Annotated[dict[Name, EntryList], Field(max_length=MAX_CAUSAL_MODELS)]


class PartSpec(BaseModel):
    model_config = ConfigDict(extra="forbid")

    function: Text = Field(description="One-line function of the part.")
    aliases: list[PartName] = Field(default_factory=list, max_length=MAX_ALIASES, description="Other names, e.g. basu2025 ids.")


class AssemblySpec(BaseModel):
    model_config = ConfigDict(extra="forbid")

    connections: PairList = Field(description="Ground-truth connections (pairs).")
    causal_model: PairList = Field(description="Expert causal model (pairs).")
    causal_models: ModelDict = Field(default_factory=dict, description="Further causal models by name (pairs each).")

    @field_validator("causal_models", mode="before")
    @classmethod
    def _distinct_models(cls, v: Any) -> Any:
        return _distinct_keys(v, "causal model")


class TroubleshootingSpec(BaseModel):
    model_config = ConfigDict(extra="forbid")

    problem: Text = Field(description="The observable malfunction.")
    faults: EntryList = Field(description="Possible fault locations (parts or pairs).")
    causal_model: EntryList = Field(description="Expert causal model, trimmed at the malfunction.")
    causal_models: ModelDict = Field(default_factory=dict, description="Further causal models by name (parts or pairs each).")

    @field_validator("causal_models", mode="before")
    @classmethod
    def _distinct_models(cls, v: Any) -> Any:
        return _distinct_keys(v, "causal model")


class ObjectFile(BaseModel):
    """The raw, schema-checked content of an object file (before name resolution)."""

    model_config = ConfigDict(extra="forbid")

    name: str = Field(pattern=r"^[A-Za-z0-9_\-]+$", max_length=MAX_NAME_CHARS,
                      description="The object's id: letters, digits, _ and -.")
    display_name: Name | None = Field(None, description="The name shown to a person (default: the id, _ as spaces).")
    function: Text = Field(description="Function of the whole object.")
    parts: dict[PartName, PartSpec] = Field(max_length=MAX_PARTS, description="Each part by name, with its function and aliases.")

    @field_validator("parts", mode="before")
    @classmethod
    def _distinct_parts(cls, v: Any) -> Any:
        return _distinct_keys(v, "part")
    assembly: AssemblySpec
    troubleshooting: TroubleshootingSpec
