"""Experiment configs: a validated YAML description of a grid of episodes (DESIGN §7).

An experiment is data: the config names the objects, tasks, planners (with their options),
α, β, the simulation budget, runs per cell, the fault locations and the seed. Everything is
checked when the config is loaded — object files, fault names, causal models, planner names
and planner options — so a bad config fails before any episode runs, with a message that
names the file and the field.

```yaml
name: quick                     # experiment id in the store (default: the file name)
objects: [wall_lamp, my_lamp.yaml]
tasks: [assembly, troubleshooting]
planners:
  - name: pomcp+hcm
    options: {simulations: 1024}
  - name: llm+hcm
    label: llm+hcm (smollm2)     # how results and figures name it (default: the name)
    options: {llm: smollm2, beta: 0.7}
alpha: 0.9                      # given to every planner that takes `alpha` and does not set it
beta: 0.7                       # likewise `beta`
simulations: 16384              # likewise `simulations`
runs: 10                        # runs per (object, task, fault, planner) cell
seed: 2025
faults: all                     # all | N (the first N of each object) | {object: [fault, ...]}
causal_model: expert            # the HCM given to the planners that use one
```
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from functools import cached_property
from importlib import resources
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from causalplan._yaml import load_yaml_text, read_yaml_mapping
from causalplan.errors import CausalplanError, ConfigError
from causalplan.limits import MAX_EPISODES, has_control_chars, short_list
from causalplan.objects import CATALOGUE, ObjectModel, Task, load_object
from causalplan.options import Options
from causalplan.planners.options import AlphaOption, BetaOption, POMCPOptions
from causalplan.planners.registry import planner_info
from causalplan.planners.registry import planners as registered_planners
from causalplan.redact import redact_json

#: Config-wide settings handed to every planner that declares an option of that name.
GLOBAL_SETTINGS = ("alpha", "beta", "simulations")
_GLOBAL_DECLARATIONS: dict[str, type[Options]] = {"alpha": AlphaOption, "beta": BetaOption, "simulations": POMCPOptions}


class PlannerSpec(BaseModel):
    """One planner of the grid."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    name: str = Field(description="A registered planner name: greedy, random, oracle, llm, llm+hcm, pomcp, pomcp+hcm.")
    options: dict[str, Any] = Field(default_factory=dict, description="The planner's declared options (`causalplan planners`).")
    label: str | None = Field(default=None, description="The name results and figures use (default: `name`).")
    concurrency: Literal["auto", "process", "thread"] = Field(
        default="auto",
        description="How the local executor runs it: processes (CPU-bound), threads (HTTP LLM calls), or as declared.",
    )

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
    runs: int = Field(default=10, ge=1, description="Runs per (object, task, fault, planner) cell.")
    seed: int = Field(default=0, ge=0)
    faults: Literal["all"] | int | dict[str, list[str]] = "all"
    causal_model: str = "expert"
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
        for i, label in enumerate(labels):
            if labels.index(label) != i:
                raise ValueError(
                    f"planners[{i}]: two planners are called {label!r}; give each a distinct `label`"
                )
        if len(set(self.tasks)) != len(self.tasks):
            raise ValueError("tasks: a task is listed twice")
        if len(set(self.objects)) != len(self.objects):
            raise ValueError("objects: an object is listed twice")
        for pair in self.comparisons or []:
            for label in pair:
                if label not in labels:
                    raise ValueError(f"comparisons: {label!r} is not a planner label ({short_list(labels)})")
        return self


@dataclass(frozen=True)
class ResolvedPlanner:
    """A planner with the config-wide settings merged into its options."""

    name: str
    label: str
    options: dict[str, Any]
    concurrency: str  # process | thread


@dataclass(frozen=True)
class ResolvedObject:
    ref: str  # catalogue name or absolute file path, as load_object takes it
    name: str
    digest: str  # sha256 of the object file


@dataclass
class Experiment:
    """A validated config, with its objects loaded and its planners resolved."""

    config: ExperimentConfig
    source: str
    objects: list[ResolvedObject]
    planners: list[ResolvedPlanner]
    faults: dict[str, list[str]]  # object name -> fault labels run for troubleshooting

    @property
    def name(self) -> str:
        return self.config.name

    def canonical(self) -> dict[str, Any]:
        """What determines the episodes: the hash covers exactly this."""
        c = self.config
        return {
            "objects": [{"name": o.name, "sha256": o.digest} for o in self.objects],
            "tasks": [str(t) for t in c.tasks],
            "planners": [
                {"name": p.name, "label": p.label, "options": redact_json(p.options),  # no credentials stored or hashed
                 **({"files": files} if (files := self.option_files.get(p.label)) else {})}
                for p in self.planners
            ],
            "runs": c.runs,
            "seed": c.seed,
            "faults": self.faults,
            "causal_model": c.causal_model,
        }

    @cached_property
    def option_files(self) -> dict[str, dict[str, str]]:
        """Planner label -> {option: digest of the file the option names}, for planners with any."""
        return {p.label: files for p in self.planners if (files := option_file_digests(p.options))}

    @cached_property
    def config_hash(self) -> str:
        text = json.dumps(self.canonical(), sort_keys=True, separators=(",", ":"), default=str)
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    def to_json(self) -> dict[str, Any]:
        """The config as stored with the experiment (reports read labels and comparisons from it)."""
        return {
            "name": self.name,
            "description": self.config.description,
            "source": self.source,
            "config_hash": self.config_hash,
            **self.canonical(),
            "comparisons": [list(p) for p in self.config.comparisons] if self.config.comparisons else None,
            "alpha": self.config.alpha,
            "beta": self.config.beta,
            "simulations": self.config.simulations,
        }


#: Option values that name a file after a prefix (``scripted:FILE``, ``gguf:PATH``).
_FILE_PREFIXES = ("scripted:", "gguf:")
_WHOLE_FILE_LIMIT = 16 * 2**20


def file_digest(path: Path) -> str:
    """SHA-256 of a file's content; for files over 16 MiB (models) of its size and first and last MiB."""
    h = hashlib.sha256()
    size = path.stat().st_size
    with path.open("rb") as f:
        if size <= _WHOLE_FILE_LIMIT:
            h.update(f.read())
        else:
            h.update(f"size={size};".encode())
            h.update(f.read(2**20))
            f.seek(size - 2**20)
            h.update(f.read(2**20))
    return h.hexdigest()[:16]


def option_file_digests(options: dict[str, Any]) -> dict[str, str]:
    """{option: file digest} for every option whose value names an existing file (``scripted:FILE``,
    ``gguf:PATH``, ``PATH.gguf``, any path), so the config hash follows the file's content."""
    out: dict[str, str] = {}
    for key, value in sorted(options.items()):
        if not isinstance(value, str) or not value.strip():
            continue
        text = value.strip()
        for prefix in _FILE_PREFIXES:
            if text.lower().startswith(prefix):
                text = text[len(prefix):]
                break
        try:
            path = Path(text).expanduser()
            if path.is_file():
                out[key] = file_digest(path)
        except (OSError, ValueError) as exc:
            raise ConfigError(f"option {key}: cannot read {text}: {exc}") from None
    return out


# ----- presets ------------------------------------------------------------------------
def _presets_dir() -> Path:
    return Path(str(resources.files("causalplan.experiments") / "presets"))


def list_presets() -> dict[str, str]:
    """Preset name -> first line of its description."""
    out = {}
    for path in sorted(_presets_dir().glob("*.yaml")):
        raw = load_yaml_text(path.read_text(encoding="utf-8")) or {}
        out[path.stem] = str(raw.get("description", "")).strip().splitlines()[0] if raw.get("description") else ""
    return out


def preset_path(name: str) -> Path:
    path = _presets_dir() / f"{name}.yaml"
    if not path.is_file():
        raise ConfigError(f"unknown preset {name!r}; choose one of {', '.join(list_presets())} or give a config file")
    return path


# ----- loading --------------------------------------------------------------------------
def load_config(config: str | Path, *, skip_unavailable: bool = False) -> Experiment:
    """Load and fully validate a config file, or a preset by name (``quick``, ``paper``).

    ``skip_unavailable`` drops (with a warning on the returned experiment) planners whose
    module does not exist yet, instead of rejecting the config.
    """
    text = str(config)
    path = Path(text)
    if not path.exists() and "/" not in text and not text.endswith((".yaml", ".yml")):
        path = preset_path(text)
    source = str(path)
    raw = read_yaml_mapping(path, ConfigError, "objects, tasks and planners")
    raw.setdefault("name", path.stem)
    return validate_config(raw, source=source, base_dir=path.parent, skip_unavailable=skip_unavailable)


def validate_config(
    raw: dict[str, Any], *, source: str = "<config>", base_dir: Path | None = None, skip_unavailable: bool = False
) -> Experiment:
    """Validate a config mapping against the catalogue and the planner registry."""
    try:
        cfg = ExperimentConfig.model_validate(raw)
    except ValidationError as exc:
        err = exc.errors()[0]
        loc = ".".join(str(x) for x in err["loc"]) or "(top level)"
        msg = err["msg"].removeprefix("Value error, ")
        more = f" (and {len(exc.errors()) - 1} more problems)" if len(exc.errors()) > 1 else ""
        raise ConfigError(f"{source}: {loc}: {msg}{more}") from None

    def fail(field: str, what: str) -> ConfigError:
        return ConfigError(f"{source}: {field}: {what}")

    objects: list[ResolvedObject] = []
    models: dict[str, ObjectModel] = {}
    for i, ref in enumerate(cfg.objects):
        resolved_ref = ref
        if ref not in CATALOGUE:
            p = Path(ref)
            if not p.is_absolute() and base_dir is not None and (base_dir / p).exists():
                p = base_dir / p
            resolved_ref = str(p.resolve()) if p.exists() else ref
        try:
            obj = load_object(resolved_ref)
        except CausalplanError as exc:
            raise fail(f"objects[{i}]", str(exc)) from None
        if obj.name in models:
            raise fail(f"objects[{i}]", f"two objects are named {obj.name!r}")
        file = Path(obj.source) if obj.source else None
        digest = hashlib.sha256(file.read_bytes()).hexdigest()[:16] if file and file.is_file() else ""
        models[obj.name] = obj
        objects.append(ResolvedObject(ref=resolved_ref, name=obj.name, digest=digest))
        for task in cfg.tasks:
            if cfg.causal_model not in obj.causal_models.get(task, {}):
                known = ", ".join(obj.causal_models.get(task, {})) or "none"
                raise fail("causal_model", f"{obj.name} has no {task} causal model {cfg.causal_model!r} (known: {known})")

    faults: dict[str, list[str]] = {}
    if isinstance(cfg.faults, dict):
        for name in cfg.faults:
            if name not in models:
                raise fail(f"faults.{name}", f"not one of the experiment's objects ({short_list(models)})")
    for name, obj in models.items():
        labels = [f.label for f in obj.faults]
        if cfg.faults == "all":
            chosen = labels
        elif isinstance(cfg.faults, int):
            chosen = labels[: cfg.faults]
        else:
            chosen = []
            for j, text in enumerate(cfg.faults.get(name, labels)):
                where = f"faults.{name}[{j}]"
                try:
                    attr = obj.parse_attribute(text)
                except CausalplanError as exc:
                    raise fail(where, str(exc)) from None
                if attr not in obj.faults:
                    raise fail(where, f"{attr.label!r} is not a fault of {name} ({short_list(labels)})")
                if attr.label in chosen:
                    raise fail(where, f"fault {attr.label!r} is listed twice")
                chosen.append(attr.label)
            if not chosen:
                raise fail(f"faults.{name}", "the list is empty")
        faults[name] = chosen

    cells = sum(len(faults[name]) if Task(t) is Task.TROUBLESHOOTING else 1 for name in models for t in cfg.tasks)
    n_episodes = cells * cfg.runs * len(cfg.planners)  # counted before anything is expanded
    if n_episodes > MAX_EPISODES:
        raise fail("runs", f"the grid has {n_episodes:,} episodes; at most {MAX_EPISODES:,} (split it into several experiments)")

    settings = {}
    for key, model in _GLOBAL_DECLARATIONS.items():  # α, β, simulations: checked by their declarations
        settings[key] = getattr(model.validated(source, {key: getattr(cfg, key)}), key)
    cfg = cfg.model_copy(update=settings)

    planners: list[ResolvedPlanner] = []
    for i, spec in enumerate(cfg.planners):
        where = f"planners[{i}] ({spec.display})"
        registered = registered_planners()
        if spec.name not in registered:
            raise fail(where, f"unknown planner {spec.name!r}; choose one of {', '.join(registered)}")
        info = planner_info(spec.name)
        options = dict(spec.options)
        for key in GLOBAL_SETTINGS:
            if info.declares(key) and key not in options:
                options[key] = getattr(cfg, key)
        try:
            info.validate(options)  # the declaration only: no planner is built, no model loaded
            concurrency = spec.concurrency if spec.concurrency != "auto" else info.runs_in(options)
        except CausalplanError as exc:
            raise fail(f"{where}.options", str(exc)) from None
        missing = info.missing(options)
        if missing:
            if skip_unavailable:
                continue
            raise fail(where, f"planner {spec.name!r} is not available ({missing}); remove it from the config "
                       "or pass --skip-unavailable")
        planners.append(ResolvedPlanner(spec.name, spec.display, _jsonable(options), concurrency))
    if not planners:
        raise fail("planners", "none of the planners is available")
    available = {p.label for p in planners}
    if cfg.comparisons and skip_unavailable:
        kept = [c for c in cfg.comparisons if set(c) <= available]
        cfg = cfg.model_copy(update={"comparisons": kept or None})
    return Experiment(config=cfg, source=source, objects=objects, planners=planners, faults=faults)


def _jsonable(options: dict[str, Any]) -> dict[str, Any]:
    """Options as plain JSON values (so they hash and store the same everywhere)."""
    try:
        return dict(json.loads(json.dumps(options, sort_keys=True)))
    except TypeError as exc:
        raise ConfigError(f"planner options must be plain YAML values: {exc}") from None
