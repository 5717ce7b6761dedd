"""The object file format (DESIGN §2), validated with pydantic.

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
"""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field

#: An entry of an edge list: ``[a, b]`` (a pair) or ``a`` (the part itself).
EntrySpec = str | list[str]


class PartSpec(BaseModel):
    model_config = ConfigDict(extra="forbid")

    function: str = Field(min_length=1, description="One-line function of the part.")
    aliases: list[str] = Field(default_factory=list, description="Other names, e.g. basu2025 ids.")


class AssemblySpec(BaseModel):
    model_config = ConfigDict(extra="forbid")

    connections: list[list[str]] = Field(description="Ground-truth connections (pairs).")
    causal_model: list[list[str]] = Field(description="Expert causal model (pairs).")
    causal_models: dict[str, list[EntrySpec]] = Field(default_factory=dict)


class TroubleshootingSpec(BaseModel):
    model_config = ConfigDict(extra="forbid")

    problem: str = Field(min_length=1, description="The observable malfunction.")
    faults: list[EntrySpec] = Field(description="Possible fault locations (parts or pairs).")
    causal_model: list[EntrySpec] = Field(description="Expert causal model, trimmed at the malfunction.")
    causal_models: dict[str, list[EntrySpec]] = Field(default_factory=dict)


class ObjectFile(BaseModel):
    """The raw, schema-checked content of an object file (before name resolution)."""

    model_config = ConfigDict(extra="forbid")

    name: str = Field(pattern=r"^[A-Za-z0-9_\-]+$")
    display_name: str | None = None
    function: str = Field(min_length=1, description="Function of the whole object.")
    parts: dict[str, PartSpec]
    assembly: AssemblySpec
    troubleshooting: TroubleshootingSpec
