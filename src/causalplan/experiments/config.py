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
causal_model: expert            # the HCM(s) given to the planners that use one: a spec or a list
```

``causal_model``, ``alpha`` and ``beta`` may be lists (``alpha`` and ``beta`` also
``{start, stop, step}``): each value is a grid axis, paired on the same seeds
(:mod:`causalplan.experiments.axes`).
"""

from __future__ import annotations

import hashlib
import itertools
import json
from dataclasses import dataclass, field
from functools import cached_property
from importlib import resources
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from causalplan._yaml import load_yaml_text, read_yaml_mapping
from causalplan.digest import file_digest
from causalplan.errors import CausalplanError, ConfigError, did_you_mean
from causalplan.experiments.axes import SYMBOL, causal_model_specs, sweep_values, variant_label
from causalplan.limits import MAX_EPISODES, MAX_INT, MAX_NAME_CHARS, has_control_chars, short_list
from causalplan.objects import CATALOGUE, CausalModel, ObjectModel, Task, load_object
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
        return v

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
    base_label: str = ""  # the config's label (``label`` adds the swept values)
    axes: dict[str, Any] = field(default_factory=dict, hash=False)  # swept α / β values of this variant
    uses_hcm: bool = False
    evolve: bool = False
    #: the options whose file paths were resolved, as hashed: a declared input file by its name (its
    #: content is hashed apart, under "files"), ``cache_path`` as the config wrote it
    hashed: dict[str, Any] = field(default_factory=dict, hash=False)
    #: the options set that are declared operational (retries, budgets, the cache): not in the config hash
    operational: frozenset[str] = frozenset()


@dataclass(frozen=True)
class ResolvedObject:
    ref: str  # catalogue name or absolute file path, as load_object takes it
    name: str
    digest: str  # sha256 of the object file


def _hash(canonical: dict[str, Any]) -> str:
    text = json.dumps(canonical, sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


@dataclass
class Experiment:
    """A validated config, with its objects loaded and its planners resolved."""

    config: ExperimentConfig
    source: str
    objects: list[ResolvedObject]
    planners: list[ResolvedPlanner]
    faults: dict[str, list[str]]  # object name -> fault labels run for troubleshooting
    #: (object, task) -> the causal models of the axis (an ``llm:SPEC`` entry is its spec until elicited)
    causal_models: dict[tuple[str, str], list[Any]] = field(default_factory=dict)
    sweeps: dict[str, list[Any]] = field(default_factory=dict)  # alpha / beta -> the axis values
    comparisons: list[tuple[str, str]] | None = None  # the config's pairs, expanded over swept variants
    data_dir: str | None = None

    @property
    def name(self) -> str:
        return self.config.name

    @property
    def legacy_causal_model(self) -> bool:
        """One spec naming the object's own model (``expert`` or an attached name): hashed as before the axis."""
        raw = self.config.causal_model
        if not isinstance(raw, str):
            return False
        return all(len(v) == 1 and isinstance(v[0], CausalModel) and v[0].name == raw.strip()
                   for v in self.causal_models.values())

    @property
    def multi_model(self) -> bool:
        """Whether an object and task has several causal models (then episode keys name the model)."""
        return any(len(v) > 1 for v in self.causal_models.values())

    def models_for(self, obj: str, task: str) -> list[CausalModel]:
        """The causal models of the axis for ``obj`` and ``task``; an ``llm:SPEC`` is elicited here, once."""
        models = self.causal_models.get((obj, str(task)))
        if models is None:
            return []
        if any(isinstance(m, str) for m in models):
            from causalplan.objects.sources import resolve_causal_models

            ref = next(o.ref for o in self.objects if o.name == obj)
            loaded = load_object(ref)
            models[:] = [m if isinstance(m, CausalModel) else
                         resolve_causal_models(loaded, task, m, data_dir=self.data_dir, seed=self.config.seed)[0]
                         for m in models]
        return list(models)

    def canonical(self, *, operational: bool = False) -> dict[str, Any]:
        """What determines the episodes: the hash covers exactly this. ``operational``: with the options
        declared operational (retries, budgets, the cache) too, as the store keeps the config, and as
        hashes were taken before they were left out (:attr:`legacy_config_hash`)."""
        c = self.config

        def options(p: ResolvedPlanner) -> dict[str, Any]:
            values = {**p.options, **p.hashed}
            return redact_json(values if operational else {k: v for k, v in values.items() if k not in p.operational})

        return {
            "objects": [{"name": o.name, "sha256": o.digest} for o in self.objects],
            "tasks": [str(t) for t in c.tasks],
            "planners": [
                {"name": p.name, "label": p.label, "options": options(p),  # no credentials
                 **({"files": files} if (files := self.option_files.get(p.label)) else {})}
                for p in self.planners
            ],
            "runs": c.runs,
            "seed": c.seed,
            "faults": self.faults,
            "causal_model": c.causal_model,
            **({} if self.legacy_causal_model else {"causal_models": {
                # an llm:SPEC model by its spec: it is elicited when the grid expands, after the hash is taken
                f"{o}/{t}": [f"{m.name}@{m.digest()}" if isinstance(m, CausalModel) and not m.name.startswith("llm:")
                             else (m.name if isinstance(m, CausalModel) else m) for m in models]
                for (o, t), models in self.causal_models.items()
            }}),
            **({"on_bad_model": c.on_bad_model} if c.on_bad_model != "error" else {}),
        }

    @cached_property
    def option_files(self) -> dict[str, dict[str, str]]:
        """Planner label -> {option: digest of the file the option names}, for planners with any."""
        return {p.label: files for p in self.planners if (files := option_file_digests(p.options))}

    @cached_property
    def config_hash(self) -> str:
        return _hash(self.canonical())

    @cached_property
    def legacy_config_hash(self) -> str:
        """The hash as taken before operational options were left out: a store written then still resumes."""
        return _hash(self.canonical(operational=True))

    def to_json(self) -> dict[str, Any]:
        """The config as stored with the experiment (reports read labels and comparisons from it)."""
        return {
            "name": self.name,
            "description": self.config.description,
            "source": self.source,
            "config_hash": self.config_hash,
            **self.canonical(operational=True),
            "comparisons": [list(p) for p in self.comparisons] if self.comparisons else None,
            "alpha": self.sweeps["alpha"] if len(self.sweeps.get("alpha", ())) > 1 else self.config.alpha,
            "beta": self.sweeps["beta"] if len(self.sweeps.get("beta", ())) > 1 else self.config.beta,
            "simulations": self.config.simulations,
        }


def option_file_digests(options: dict[str, Any]) -> dict[str, str]:
    """{option: content digest} for the input files the options name — those the LLM backend's
    declaration calls files (``scripted:FILE``, ``gguf:PATH``, ``PATH.gguf``, ``model_path``) —
    so the config hash follows the files' content (not their path)."""
    out: dict[str, str] = {}
    for key, text in sorted(_declared_files(options).items()):
        try:
            path = Path(text).expanduser()
            if path.is_file():
                out[key] = file_digest(path)[:16]
        except (OSError, ValueError) as exc:
            raise ConfigError(f"option {key}: cannot read {text}: {exc}") from None
    return out


def _declared_files(options: dict[str, Any]) -> dict[str, str]:
    """{option: path} for the input files the LLM backend of ``options`` declares (the spec's and the options')."""
    from causalplan.llm.backends.registry import match_spec, spec_files

    spec = options.get("llm")
    if not isinstance(spec, str):
        return {}
    try:
        info = match_spec(spec)[0]
        found = spec_files(spec)
    except ConfigError:
        return {}
    out = {"llm" if len(found) == 1 else f"llm.{k}": v for k, v in found.items()}
    out.update({k: v for k, v in options.items() if k in info.files and isinstance(v, str) and v.strip()})
    return out


def _resolve_option_files(
    info: Any, options: dict[str, Any], base_dir: Path | None
) -> tuple[dict[str, Any], dict[str, Any]]:
    """The options with relative file paths resolved against the config's folder (like objects;
    else the working directory), and what the hash takes for them instead of the absolute path."""
    from causalplan.llm.backends.registry import match_spec, with_spec_files

    def resolve(text: str, output: bool = False) -> str:
        path = Path(text.strip()).expanduser()
        if path.is_absolute():
            return str(path)
        if base_dir is not None and ((base_dir / path).exists() or (output and not path.exists())):
            return str((base_dir / path).resolve())
        return str(path.resolve()) if path.exists() else text  # a missing input file: the error names it as written

    out, hashed = dict(options), {}
    spec = options.get("llm")
    if info.declares("llm") and isinstance(spec, str):
        try:
            backend = match_spec(spec)[0]
        except ConfigError:
            backend = None  # reported by the planner's validation
        if backend is not None:
            out["llm"] = with_spec_files(spec, resolve)
            hashed["llm"] = with_spec_files(spec, lambda t: Path(t.strip()).name)
            for key in backend.files:
                if isinstance(options.get(key), str) and options[key].strip():
                    out[key], hashed[key] = resolve(options[key]), Path(options[key].strip()).name
    if info.declares("cache_path") and isinstance(options.get("cache_path"), str) and options["cache_path"].strip():
        out["cache_path"], hashed["cache_path"] = resolve(options["cache_path"], output=True), options["cache_path"]
    return out, {k: v for k, v in hashed.items() if out[k] != v}


# ----- presets ------------------------------------------------------------------------
def _presets_dir() -> Path:
    return Path(str(resources.files("causalplan.experiments") / "presets"))


def list_presets() -> dict[str, str]:
    """Preset name -> its whole description, on one line."""
    out = {}
    for path in sorted(_presets_dir().glob("*.yaml")):
        raw = load_yaml_text(path.read_text(encoding="utf-8")) or {}
        out[path.stem] = " ".join(str(raw.get("description") or "").split())
    return out


def preset_path(name: str) -> Path:
    path = _presets_dir() / f"{name}.yaml"
    if not path.is_file():
        raise ConfigError(f"unknown preset {name!r}{did_you_mean(name, list_presets())}; choose one of "
                          f"{', '.join(list_presets())} or give a config file")
    return path


# ----- loading --------------------------------------------------------------------------
def load_config(
    config: str | Path, *, skip_unavailable: bool = False, data_dir: str | Path | None = None,
    causal_model: Any = None,
) -> Experiment:
    """Load and fully validate a config file, or a preset by name (``quick``, ``paper``).

    ``skip_unavailable`` drops (with a warning on the returned experiment) planners whose
    module does not exist yet, instead of rejecting the config. ``data_dir`` is the folder of
    Basu et al.'s causal-model files (default ``$CAUSALPLAN_BASU2025_DIR``, else ``../shared/basu2025``);
    ``causal_model`` replaces the config's ``causal_model:`` (a spec or a list).
    """
    text = str(config)
    path = Path(text)
    if not path.exists() and "/" not in text and not text.endswith((".yaml", ".yml")):
        path = preset_path(text)
    source = str(path)
    raw = read_yaml_mapping(path, ConfigError, "objects, tasks and planners")
    raw.setdefault("name", path.stem)
    if causal_model is not None:
        raw["causal_model"] = causal_model
    return validate_config(raw, source=source, base_dir=path.parent, skip_unavailable=skip_unavailable, data_dir=data_dir)


def validate_config(
    raw: dict[str, Any], *, source: str = "<config>", base_dir: Path | None = None, skip_unavailable: bool = False,
    data_dir: str | Path | None = None,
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

    try:
        specs_by_task = causal_model_specs(cfg.causal_model, cfg.tasks)
    except ConfigError as exc:
        raise fail(*str(exc).split(": ", 1)) from None
    objects: list[ResolvedObject] = []
    models: dict[str, ObjectModel] = {}
    causal_models: dict[tuple[str, str], list[Any]] = {}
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
        digest = file_digest(file)[:16] if file and file.is_file() else ""
        models[obj.name] = obj
        objects.append(ResolvedObject(ref=resolved_ref, name=obj.name, digest=digest))
        for task in cfg.tasks:
            causal_models[(obj.name, str(task))] = _resolve_models(
                obj, task, specs_by_task[task], cfg, base_dir, data_dir, isinstance(cfg.causal_model, dict), fail
            )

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

    settings: dict[str, Any] = {}
    sweeps: dict[str, list[Any]] = {}
    for key, model in _GLOBAL_DECLARATIONS.items():  # α, β, simulations: checked by their declarations
        raw_value = getattr(cfg, key)
        try:
            values = sweep_values(key, raw_value) if key in SYMBOL else [raw_value]
        except ConfigError as exc:
            raise fail(*str(exc).split(": ", 1)) from None
        checked = []
        for j, value in enumerate(values):
            where = f"{source}: {key}[{j}]" if len(values) > 1 else source
            checked.append(getattr(model.validated(where, {key: value}), key))
        sweeps[key] = checked
        if len(checked) == 1:
            settings[key] = checked[0]
    cfg = cfg.model_copy(update=settings)

    planners: list[ResolvedPlanner] = []
    for i, spec in enumerate(cfg.planners):
        where = f"planners[{i}] ({spec.display})"
        registered = registered_planners()
        if spec.name not in registered:
            raise fail(where, f"unknown planner {spec.name!r}{did_you_mean(spec.name, registered)}; "
                       f"choose one of {', '.join(registered)}")
        info = planner_info(spec.name)
        options, hashed = _resolve_option_files(info, dict(spec.options), base_dir)
        for key in GLOBAL_SETTINGS:
            if info.declares(key) and key not in options:
                options[key] = sweeps[key][0]
        swept = [k for k in SYMBOL if len(sweeps[k]) > 1 and info.uses_hcm and info.declares(k) and k not in spec.options]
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
        evolve = bool(options.get("evolve", False))
        for combo in itertools.product(*(sweeps[k] for k in swept)):
            axes = dict(zip(swept, combo, strict=True))
            planners.append(ResolvedPlanner(
                spec.name, variant_label(spec.display, axes), _jsonable({**options, **axes}), concurrency,
                base_label=spec.display, axes=axes, uses_hcm=info.uses_hcm, evolve=evolve, hashed=hashed,
                operational=frozenset(info.operational(options)),
            ))
    if not planners:
        raise fail("planners", "none of the planners is available")
    n_episodes = sum(
        (len(faults[o.name]) if Task(t) is Task.TROUBLESHOOTING else 1) * cfg.runs
        * sum(len(causal_models[(o.name, str(t))]) if p.uses_hcm else 1 for p in planners)
        for o in objects for t in cfg.tasks
    )
    if n_episodes > MAX_EPISODES:
        raise fail("causal_model" if len(planners) == len(cfg.planners) else "alpha",
                   f"the grid has {n_episodes:,} episodes; at most {MAX_EPISODES:,} (split it into several experiments)")
    if cfg.comparisons and skip_unavailable:
        kept = [c for c in cfg.comparisons if {p.base_label for p in planners} >= set(c)]
        cfg = cfg.model_copy(update={"comparisons": kept or None})
    comparisons = _expand_comparisons(cfg.comparisons, planners) if cfg.comparisons else None
    return Experiment(config=cfg, source=source, objects=objects, planners=planners, faults=faults,
                      causal_models=causal_models, sweeps=sweeps, comparisons=comparisons,
                      data_dir=None if data_dir is None else str(data_dir))


def _expand_comparisons(pairs: list[tuple[str, str]], planners: list[ResolvedPlanner]) -> list[tuple[str, str]]:
    """(treatment, baseline) config labels as pairs of variant labels that agree on their shared swept values."""
    out = []
    for t, b in pairs:
        for x in (p for p in planners if p.base_label == t):
            for y in (p for p in planners if p.base_label == b):
                if all(x.axes[k] == y.axes[k] for k in set(x.axes) & set(y.axes)):
                    out.append((x.label, y.label))
    return out


_KEYWORD_KINDS = ("expert", "none", "crowd", "aggregate", "ensemble", "chatgpt", "llm")


def _resolve_models(
    obj: ObjectModel, task: Task, specs: list[str], cfg: ExperimentConfig, base_dir: Path | None,
    data_dir: str | Path | None, per_task: bool, fail: Any,
) -> list[Any]:
    """The causal models ``specs`` name for ``obj`` and ``task`` (an ``llm:SPEC`` stays its spec, elicited later)."""
    from causalplan.objects.sources import parse_causal_model_spec, resolve_causal_models

    out: list[Any] = []
    field_name = f"causal_model.{task}" if per_task else "causal_model"
    for i, text in enumerate(specs):
        raw = cfg.causal_model[str(task)] if per_task else cfg.causal_model
        where = f"{field_name}[{i}]" if isinstance(raw, list) else field_name
        spec = _relative_to(text, base_dir)
        try:
            parsed = parse_causal_model_spec(spec)
            if parsed.kind == "llm":
                from causalplan.llm.backends.registry import match_spec

                match_spec(parsed.arg)  # the backend spec is checked now; the model is elicited when the grid expands
                found: list[Any] = [spec]
            else:
                found = list(resolve_causal_models(obj, task, spec, data_dir=data_dir, seed=cfg.seed,
                                                   on_bad_model=cfg.on_bad_model))
        except CausalplanError as exc:
            raise fail(where, f"{text!r} for {obj.name} {task}: {exc}") from None
        if not found:
            raise fail(where, f"{text!r} names no causal model for {obj.name} {task}")
        names = [m.name if isinstance(m, CausalModel) else f"llm:{m[4:].strip()}" for m in out]
        for m in found:
            name = m.name if isinstance(m, CausalModel) else f"llm:{m[4:].strip()}"
            if name in names:
                raise fail(where, f"{text!r} names {name} for {obj.name} {task}, which an earlier entry names too")
            names.append(name)
            out.append(m)
    return out


def _relative_to(spec: str, base_dir: Path | None) -> str:
    """A FILE or FILE:LINE spec relative to the config's folder, when the file is there (not in the working directory)."""
    if base_dir is None or spec.lower().split(":")[0].split("#")[0] in _KEYWORD_KINDS:
        return spec
    path, _, line = spec.rpartition(":") if ":" in spec and spec.rpartition(":")[2].isdigit() else (spec, "", "")
    if Path(path).expanduser().is_file() or not (base_dir / path).is_file():
        return spec
    return str((base_dir / path).resolve()) + (f":{line}" if line else "")


def _jsonable(options: dict[str, Any]) -> dict[str, Any]:
    """Options as plain JSON values (so they hash and store the same everywhere)."""
    try:
        return dict(json.loads(json.dumps(options, sort_keys=True)))
    except TypeError as exc:
        raise ConfigError(f"planner options must be plain YAML values: {exc}") from None
