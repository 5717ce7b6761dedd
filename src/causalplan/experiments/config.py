"""Experiment configs: a validated YAML description of a grid of episodes (docs/design.md#grid).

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

This module loads and validates a config, step by step (:func:`validate_config`); the config's
pydantic model is :mod:`.config_schema`, the validated experiment :mod:`.experiment`, and the
options naming files :mod:`.option_files` (their names are re-exported here).
"""

from __future__ import annotations

import hashlib
import itertools
import json
import re
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

from pydantic import ValidationError

from causalplan._yaml import load_yaml_text, read_yaml_mapping
from causalplan.digest import file_digest
from causalplan.errors import CausalplanError, ConfigError, UnknownPlannerError, did_you_mean
from causalplan.experiments.axes import SYMBOL, causal_model_specs, sweep_values, variant_label
from causalplan.experiments.config_schema import ExperimentConfig, PlannerSpec
from causalplan.experiments.experiment import Experiment, ResolvedObject, ResolvedPlanner
from causalplan.experiments.option_files import option_file_digests, resolve_option_files
from causalplan.limits import MAX_EPISODES, short_list
from causalplan.llm.backends.registry import match_spec
from causalplan.objects import CATALOGUE, CausalModel, ObjectModel, Task, load_object
from causalplan.objects.sources import parse_causal_model_spec, resolve_causal_models
from causalplan.options import Options
from causalplan.planners.options import AlphaOption, BetaOption, POMCPOptions
from causalplan.planners.registry import planner_info

__all__ = [
    "GLOBAL_SETTINGS",
    "Experiment",
    "ExperimentConfig",
    "LLMOverride",
    "PlannerSpec",
    "ResolvedObject",
    "ResolvedPlanner",
    "list_presets",
    "load_config",
    "option_file_digests",
    "preset_path",
    "validate_config",
]

#: Config-wide settings handed to every planner that declares an option of that name.
GLOBAL_SETTINGS = ("alpha", "beta", "simulations")
_GLOBAL_DECLARATIONS: dict[str, type[Options]] = {"alpha": AlphaOption, "beta": BetaOption, "simulations": POMCPOptions}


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
@dataclass(frozen=True)
class LLMOverride:
    """The LLM of every LLM planner of a grid, set from the command line (``experiment run CONFIG --llm SPEC
    [--base-url URL] [-o key=value]``): each planner that asks an LLM (its declaration's ``llm``) gets
    ``llm: spec`` and ``options`` on top of its own planner options; the options its config gave the
    *previous* backend (``n_ctx`` of the embedded model…) are dropped, since they belong to that backend.

    The override is part of the experiment's identity: it changes the config hash, and the experiment's id
    becomes ``NAME@MODEL`` (``paper@gpt-4o``; ``~`` and six hex digits of the options' digest after it when
    ``options`` are given), so its rows never mix with the config's own run in one store and its default
    store is a file of its own (``results/paper@gpt-4o.sqlite``); ``load_config(name=…)`` names it otherwise.
    """

    spec: str
    options: dict[str, Any] = field(default_factory=dict)

    def experiment_id(self, base: str) -> str:
        info, found = match_spec(self.spec)
        value = found.get("model") or found.get("model_path") or found.get("file") or self.spec
        slug = re.sub(r"[^A-Za-z0-9._+-]+", "_", Path(str(value)).name if value != found.get("model") else str(value))
        slug = slug.strip("_.")[:60] or info.name
        if self.options:
            digest = hashlib.sha256(json.dumps(self.options, sort_keys=True, default=str).encode()).hexdigest()[:6]
            slug = f"{slug}~{digest}"
        return f"{base}@{slug}"

    def apply(self, raw: dict[str, Any]) -> dict[str, Any]:
        """``raw`` (a config mapping) with the override applied to its LLM planners, and renamed."""
        match_spec(self.spec)  # an unknown spec: one line now, naming the spec forms
        planners = raw.get("planners")
        out = dict(raw)
        if isinstance(planners, list):
            changed = []
            for entry in planners:
                name = entry.get("name") if isinstance(entry, dict) else None
                try:
                    info = planner_info(name) if isinstance(name, str) else None
                except CausalplanError:
                    info = None  # an unknown planner: the validation names it
                if info is None or not info.llm:
                    changed.append(entry)
                    continue
                own = entry.get("options") if isinstance(entry.get("options"), dict) else {}
                kept = {k: v for k, v in own.items() if info.declares(k)}  # the old backend's options go
                changed.append({**entry, "options": {**kept, **self.options, "llm": self.spec}})
            out["planners"] = changed
        out["name"] = self.experiment_id(str(raw.get("name") or "experiment"))
        return out


def load_config(
    config: str | Path, *, skip_unavailable: bool = False, data_dir: str | Path | None = None,
    causal_model: Any = None, llm: LLMOverride | None = None, name: str | None = None,
) -> Experiment:
    """Load and fully validate a config file, or a preset by name (``quick``, ``paper``).

    ``skip_unavailable`` drops (with a warning on the returned experiment) planners whose
    module does not exist yet, instead of rejecting the config. ``data_dir`` is the folder of
    Basu et al.'s causal-model files (default ``$CAUSALPLAN_BASU2025_DIR``, else ``../shared/basu2025``);
    ``causal_model`` replaces the config's ``causal_model:`` (a spec or a list); ``llm`` sets the LLM of
    every LLM planner (:class:`LLMOverride`); ``name`` replaces the experiment's id.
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
    if llm is not None:
        raw = llm.apply(raw)
    if name is not None:
        raw["name"] = name
    return validate_config(raw, source=source, base_dir=path.parent, skip_unavailable=skip_unavailable, data_dir=data_dir)



def validate_config(
    raw: dict[str, Any], *, source: str = "<config>", base_dir: Path | None = None, skip_unavailable: bool = False,
    data_dir: str | Path | None = None,
) -> Experiment:
    """Validate a config mapping against the catalogue and the planner registry, in this order: the
    fields, the causal-model specs, the objects (each with its causal models), the faults, the grid's
    size, the config-wide α / β / simulations, the planners, the size again with the axes, the comparisons.
    The first problem is one :class:`ConfigError` line naming ``source`` and the field."""
    cfg = _parsed(raw, source)
    fail = _Fail(source)
    objects, models, causal_models = _objects(cfg, base_dir, data_dir, fail)
    faults = _faults(cfg, models, fail)
    cells = sum(len(faults[name]) if Task(t) is Task.TROUBLESHOOTING else 1 for name in models for t in cfg.tasks)
    _check_size(cells * cfg.runs * len(cfg.planners), "runs", fail)  # counted before anything is expanded
    settings, sweeps = _global_settings(cfg, source, fail)
    cfg = cfg.model_copy(update=settings)
    planners = _planners(cfg, sweeps, base_dir, skip_unavailable, fail)
    n_episodes = sum(
        (len(faults[o.name]) if Task(t) is Task.TROUBLESHOOTING else 1) * cfg.runs
        * sum(len(causal_models[(o.name, str(t))]) if p.uses_hcm else 1 for p in planners)
        for o in objects for t in cfg.tasks
    )
    _check_size(n_episodes, "causal_model" if len(planners) == len(cfg.planners) else "alpha", fail)
    if cfg.comparisons and skip_unavailable:
        kept = [c for c in cfg.comparisons if {p.base_label for p in planners} >= set(c)]
        cfg = cfg.model_copy(update={"comparisons": kept or None})
    comparisons = _expand_comparisons(cfg.comparisons, planners) if cfg.comparisons else None
    return Experiment(config=cfg, source=source, objects=objects, planners=planners, faults=faults,
                      causal_models=causal_models, sweeps=sweeps, comparisons=comparisons,
                      data_dir=None if data_dir is None else str(data_dir))


@dataclass(frozen=True)
class _Fail:
    """Makes the one-line error of a config field: ``SOURCE: FIELD: WHAT``."""

    source: str

    def __call__(self, field: str, what: str) -> ConfigError:
        return ConfigError(f"{self.source}: {field}: {what}")


def _parsed(raw: dict[str, Any], source: str) -> ExperimentConfig:
    """Step 1: the fields, checked by the pydantic model (the first problem, and how many more)."""
    try:
        return ExperimentConfig.model_validate(raw)
    except ValidationError as exc:
        err = exc.errors()[0]
        loc = ".".join(str(x) for x in err["loc"]) or "(top level)"
        msg = err["msg"].removeprefix("Value error, ")
        more = f" (and {len(exc.errors()) - 1} more problems)" if len(exc.errors()) > 1 else ""
        raise ConfigError(f"{source}: {loc}: {msg}{more}") from None


def _objects(
    cfg: ExperimentConfig, base_dir: Path | None, data_dir: str | Path | None, fail: _Fail
) -> tuple[list[ResolvedObject], dict[str, ObjectModel], dict[tuple[str, str], list[Any]]]:
    """Steps 2–3: the causal-model specs per task, then each object loaded (a relative file path is
    looked up beside the config first) with the causal models of each task."""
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
    return objects, models, causal_models


def _faults(cfg: ExperimentConfig, models: dict[str, ObjectModel], fail: _Fail) -> dict[str, list[str]]:
    """Step 4: the fault labels each object runs for troubleshooting (``all``, the first N, or named)."""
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
    return faults


def _check_size(n_episodes: int, field: str, fail: _Fail) -> None:
    """Steps 5 and 8: a grid of at most :data:`~causalplan.limits.MAX_EPISODES` episodes."""
    if n_episodes > MAX_EPISODES:
        raise fail(field, f"the grid has {n_episodes:,} episodes; at most {MAX_EPISODES:,} (split it into several experiments)")


def _global_settings(cfg: ExperimentConfig, source: str, fail: _Fail) -> tuple[dict[str, Any], dict[str, list[Any]]]:
    """Step 6: α, β and simulations, each checked by its declaration; α and β may be swept (a list of
    values: an axis). Returns the single values (set on the config) and every axis's values."""
    settings: dict[str, Any] = {}
    sweeps: dict[str, list[Any]] = {}
    for key, model in _GLOBAL_DECLARATIONS.items():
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
    return settings, sweeps


def _planners(
    cfg: ExperimentConfig, sweeps: dict[str, list[Any]], base_dir: Path | None, skip_unavailable: bool, fail: _Fail
) -> list[ResolvedPlanner]:
    """Step 7: each planner by its declaration (no planner is built, no model loaded), with the
    config-wide settings it declares and one variant per combination of the swept values it uses."""
    planners: list[ResolvedPlanner] = []
    for i, spec in enumerate(cfg.planners):
        where = f"planners[{i}] ({spec.display})"
        try:
            info = planner_info(spec.name)  # a qualified name too; two plugins of this name: the line naming both
        except UnknownPlannerError as exc:
            raise fail(where, str(exc)) from None
        options, hashed = resolve_option_files(info, dict(spec.options), base_dir)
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
    return planners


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
    data_dir: str | Path | None, per_task: bool, fail: _Fail,
) -> list[Any]:
    """The causal models ``specs`` name for ``obj`` and ``task`` (an ``llm:SPEC`` stays its spec, elicited later)."""
    out: list[Any] = []
    field_name = f"causal_model.{task}" if per_task else "causal_model"
    for i, text in enumerate(specs):
        raw = cfg.causal_model[str(task)] if per_task else cfg.causal_model
        where = f"{field_name}[{i}]" if isinstance(raw, list) else field_name
        spec = _relative_to(text, base_dir)
        try:
            parsed = parse_causal_model_spec(spec)
            if parsed.kind == "llm":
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
