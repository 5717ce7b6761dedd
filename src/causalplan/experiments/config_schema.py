"""The YAML form of an experiment config as a pydantic model: each field, its type, range and default.

What the model checks alone (types, ranges, distinct labels, tasks and objects); what needs the
catalogue and the planner registry is checked by :func:`causalplan.experiments.config.validate_config`.
"""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from causalplan.limits import MAX_INT, MAX_NAME_CHARS, NameSet, check_name, has_control_chars, short_list
from causalplan.objects import Task
from causalplan.planners.options import AlphaOption, BetaOption, POMCPOptions


class PlannerSpec(BaseModel):
    """One planner of the grid."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    name: str = Field(description="A registered planner name: greedy, random, oracle, llm, llm+hcm, pomcp, pomcp+hcm.")
    options: dict[str, Any] = Field(default_factory=dict, description="The planner's declared options (`causalplan planners`).")
    label: str | None = Field(
        default=None, min_length=1, max_length=MAX_NAME_CHARS, description="The name results and figures use (default: `name`)."
    )
    concurrency: Literal["auto", "process", "thread"] = Field(
        default="auto",
        description="How the local executor runs it: processes (CPU-bound), threads (HTTP LLM calls), or as declared.",
    )

    @field_validator("label")
    @classmethod
    def _label_is_one_line(cls, v: str | None) -> str | None:
        if v is not None and has_control_chars(v):  # it is part of episode keys, CSV cells and figure legends
            raise ValueError("a label cannot contain newlines or other control characters")
        return v if v is None else check_name(v)  # the names rule: no format/bidi/surrogate characters; NFC

    @property
    def display(self) -> str:
        return self.label or self.name


class ExperimentConfig(BaseModel):
    """The grid of an experiment; see the module docstring for the YAML form."""

    model_config = ConfigDict(extra="forbid")

    name: str = Field(default="experiment", min_length=1, max_length=200, description="Experiment id in the store.")
    description: str = ""
    objects: list[str] = Field(min_length=1, description="Catalogue names or object-file paths.")
    tasks: list[Task] = Field(default_factory=lambda: [Task.ASSEMBLY, Task.TROUBLESHOOTING], min_length=1)
    planners: list[PlannerSpec] = Field(min_length=1)
    # alpha, beta and simulations are checked by the planners' declarations (validate_config)
    alpha: Any = Field(default=AlphaOption.model_fields["alpha"].default, description="Given to planners that take `alpha`.")
    beta: Any = Field(default=BetaOption.model_fields["beta"].default, description="Given to planners that take `beta`.")
    simulations: Any = Field(
        default=POMCPOptions.model_fields["simulations"].default, description="Given to planners that take `simulations`."
    )
    runs: int = Field(default=10, ge=1, strict=True, description="Runs per (object, task, fault, planner) cell.")
    seed: int = Field(default=0, ge=0, le=MAX_INT, strict=True)
    faults: Literal["all"] | int | dict[str, list[str]] = "all"
    causal_model: Any = Field(
        default="expert",
        description="The HCM(s): a causal-model spec (expert, none, crowd, crowd:N, crowd#K, aggregate, ensemble, "
        "chatgpt, llm:SPEC, FILE, FILE:LINE, NAME), a list of them, or {task: spec or list}.",
    )
    on_bad_model: Literal["error", "skip"] = Field(
        default="error", description="A malformed line of a causal-model file read whole: reject the config, or skip the line."
    )
    comparisons: list[tuple[str, str]] | None = Field(
        default=None, description="(treatment, baseline) planner labels for the headline comparison."
    )

    @field_validator("name")
    @classmethod
    def _name_is_simple(cls, v: str) -> str:
        if any(c in v for c in "/\\") or v.strip() != v:
            raise ValueError("use a plain name without slashes or surrounding spaces")
        if has_control_chars(v):
            raise ValueError("a name cannot contain newlines or other control characters")
        return v

    @field_validator("faults")
    @classmethod
    def _faults_positive(cls, v: Any) -> Any:
        if isinstance(v, int) and v < 1:
            raise ValueError("a number of faults must be at least 1")
        return v

    @model_validator(mode="after")
    def _unique(self) -> ExperimentConfig:
        labels = [p.display for p in self.planners]
        seen = NameSet()  # "LLM" and "llm" would be one column of the report; "LLM" and "LLΜ" (Greek Mu) look alike
        for i, label in enumerate(labels):
            if (clash := seen.clash(label, str(i))) is not None:
                why = clash[2]
                what = f"two planners are called {label!r}" if why == "is the same name" else f"{label!r} {why}"
                raise ValueError(f"planners[{i}]: {what}; give each a distinct `label`")
            seen.add(label, str(i))
        if len(set(self.tasks)) != len(self.tasks):
            raise ValueError("tasks: a task is listed twice")
        if len(set(self.objects)) != len(self.objects):
            raise ValueError("objects: an object is listed twice")
        for pair in self.comparisons or []:
            for label in pair:
                if label not in labels:
                    raise ValueError(f"comparisons: {label!r} is not a planner label ({short_list(labels)})")
        return self
