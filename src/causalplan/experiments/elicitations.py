"""Causal models written by an LLM as a grid axis value: elicited once, stored, reused.

A causal-model value ``llm:SPEC`` is elicited from the backend SPEC
(:func:`causalplan.llm.elicit.elicit_with_spec`: one sample, the config's seed) once per
(experiment, object, task, SPEC, seed), when a run first expands the grid, and the result is
written to the store's ``elicitations`` table: the model in the authors' line format and its
attribute digest, the prompts, the raw answers, what parsing made of them, and edge precision,
recall, F1 and Jaccard against the expert model. Every run that finds the row — a resumed run,
or a second run on the same store — plans with the stored model and asks the LLM nothing; when
two runs elicit at once, the row written first is the one both use. The backend goes through
the standard stack, so (scripted backends aside) the response cache answers a repeated
elicitation on another store, as it does planning answers.
"""

from __future__ import annotations

import logging
from typing import Any

from causalplan.errors import ConfigError
from causalplan.experiments.config import Experiment
from causalplan.experiments.store import Store
from causalplan.objects import CausalModel, ObjectModel, Task, load_object
from causalplan.objects.basu2025 import format_line, parse_line

log = logging.getLogger("causalplan.experiments")

LLM_PREFIX = "llm:"


def elicitation_row(experiment_id: str, obj: ObjectModel, spec: str, elicitation: Any) -> dict[str, Any]:
    """The ``elicitations`` row of an :class:`~causalplan.llm.elicit.Elicitation` of ``llm:SPEC`` (JSON columns as values)."""
    from causalplan.llm.elicit import grid_model

    model = grid_model(elicitation, spec)
    reference = elicitation.reference
    metrics = elicitation.aggregate_metrics if elicitation.aggregate is not None else elicitation.metrics[0]
    return {
        "experiment_id": experiment_id,
        "object": obj.name,
        "task": str(elicitation.task),
        "spec": spec,
        "seed": elicitation.seed,
        "model": model.name,
        "line": format_line(model, obj),
        "digest": model.digest(),
        "prompts": [m.model_dump() for m in elicitation.messages],
        "raw": list(elicitation.raw),
        "parsed": [
            {"status": str(p.status), "ranked": [a.label for a in p.attributes], "hallucinated": list(p.hallucinated),
             "invalid": list(p.invalid), "reasoning": p.reasoning}
            for p in elicitation.parsed
        ],
        "metrics": {**metrics.as_dict(), "reference": reference.name, "reference_digest": reference.digest()},
        "settings": {**elicitation.settings, "llm": elicitation.llm, "source": model.source,
                     "reference_line": format_line(reference, obj)},
    }


def model_from_row(obj: ObjectModel, row: dict[str, Any]) -> CausalModel:
    """The causal model a stored elicitation names (its line read back; the digest must match)."""
    task = Task(row["task"])
    where = f"the stored elicitation of {row['model']} for {obj.name} {task}"
    attrs = parse_line(str(row["line"]), obj, task, where)
    source = str((row.get("settings") or {}).get("source") or f"elicited from {row['spec']}")
    model = CausalModel(name=str(row["model"]), task=task, attributes=attrs, source=source)
    if model.digest() != row["digest"]:
        raise ConfigError(f"{where}: its line gives digest {model.digest()}, the store says {row['digest']} (a damaged store?)")
    return model


def llm_spec_of(entry: Any) -> str | None:
    """The SPEC of an ``llm:SPEC`` axis entry (still a spec string, or already elicited by the experiment), else None."""
    if isinstance(entry, str):
        from causalplan.objects.sources import parse_causal_model_spec

        parsed = parse_causal_model_spec(entry)
        return parsed.arg if parsed.kind == "llm" else None
    if isinstance(entry, CausalModel) and entry.name.startswith(LLM_PREFIX):
        return entry.name[len(LLM_PREFIX):]
    return None


def stored_grid_models(experiment: Experiment, store: Store) -> list[dict[str, Any]]:
    """Make every ``llm:SPEC`` value of ``experiment``'s causal-model axis the model stored for it in
    ``store`` — eliciting and storing it first where none is (module docstring). The experiment must be
    registered in the store. Returns the stored rows used, one per object, task and SPEC."""
    from causalplan.llm.elicit import elicit_with_spec

    seed = experiment.config.seed
    used: list[dict[str, Any]] = []
    objects: dict[str, ObjectModel] = {}
    for (name, task), models in experiment.causal_models.items():
        for i, entry in enumerate(models):
            spec = llm_spec_of(entry)
            if spec is None:
                continue
            if name not in objects:
                objects[name] = load_object(next(o.ref for o in experiment.objects if o.name == name))
            obj = objects[name]
            row = store.elicitation(experiment.name, name, task, spec, seed)
            if row is None:
                elicitation = elicit_with_spec(obj, task, spec, samples=1, seed=seed)
                row = store.add_elicitation(elicitation_row(experiment.name, obj, spec, elicitation))
                log.info("elicited %s%s for %s %s (F1 %.2f vs %s)", LLM_PREFIX, spec, name, task,
                         row["metrics"]["f1"], row["metrics"]["reference"])
            else:
                log.info("using the stored elicitation of %s%s for %s %s", LLM_PREFIX, spec, name, task)
            models[i] = model_from_row(obj, row)
            used.append(row)
    return used
