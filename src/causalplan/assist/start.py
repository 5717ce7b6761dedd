"""Starting a session: the planners that may help a person, and :func:`create_session`, which checks
everything (object, task, planner, causal model) before the session is stored."""

from __future__ import annotations

import json
import secrets
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from causalplan.assist.loading import assist_problem, causal_model_json
from causalplan.assist.session import AssistSession
from causalplan.assist.store import AssistStore
from causalplan.errors import ConfigError
from causalplan.llm.elicit import elicited_model
from causalplan.objects import ObjectModel, Task, load_object
from causalplan.objects.loader import CATALOGUE
from causalplan.objects.sources import parse_causal_model_spec, resolve_causal_model
from causalplan.planners.base import Planner
from causalplan.planners.registry import make_planner, planner_info, planners
from causalplan.planners.run import json_value, policy_belief
from causalplan.redact import redact_json


def assist_planners() -> list[str]:
    """The planners that can help a person: every planner not declared ``oracle`` (reading the ground truth)."""
    return [name for name, info in planners().items() if not info.oracle]


def refuse_oracle(planner: str) -> None:
    """A planner that reads the ground truth cannot help a person: a one-line ConfigError."""
    if planner_info(planner).oracle:
        raise ConfigError(
            f"planner {planner!r} needs the hidden ground truth, which a real object does not tell; "
            f"use one of {', '.join(assist_planners())}"
        )


def _settings(planner: Planner) -> dict[str, Any]:
    """The planner's settings as stored with the session (credentials redacted, as the episodes' are)."""
    value: dict[str, Any] = redact_json(json.loads(json.dumps(planner.settings(), default=json_value)))
    return value


def create_session(
    store: AssistStore,
    obj: ObjectModel | str,
    task: Task | str,
    planner: str = "llm+hcm",
    options: dict[str, Any] | None = None,
    causal_model: str = "expert",
    seed: int | None = None,
    *,
    object_text: str | None = None,
    object_source: str | None = None,
    say: Callable[[str], None] | None = None,
    data_dir: str | Path | None = None,
) -> AssistSession:
    """Start a session: ``obj`` is a catalogue name, a file path or a loaded object (then give
    ``object_text``, its file's text, unless it is from the catalogue). Checks everything first.
    ``say``: told what is being done while it takes a while (the web app's working page shows it);
    ``data_dir``: the folder of Basu et al.'s causal-model files (``crowd#K`` and the like; ``--data-dir``)."""
    task = Task(task)
    refuse_oracle(planner)
    options = dict(options or {})
    if isinstance(obj, str):
        source = obj
        loaded = load_object(obj)
        if obj not in CATALOGUE:
            object_text = Path(obj).read_text(encoding="utf-8")
            source = str(Path(obj).resolve())
        obj = loaded
    else:
        source = object_source or obj.name
    if object_text is None and obj.name not in CATALOGUE:
        raise ConfigError(f"object {obj.name!r} is not from the catalogue: give its file's text")
    seed = secrets.randbelow(2**31) if seed is None else int(seed)
    tell = say or (lambda what: None)
    spec = parse_causal_model_spec(causal_model)
    if spec.kind == "llm":
        tell(f"Building the causal model (asking the LLM {spec.arg})")
    hcm = resolve_causal_model(obj, task, causal_model, seed=seed, elicit=elicited_model, data_dir=data_dir)
    tell(f"Loading the {planner} planner")
    built = make_planner(planner, **options)
    problem = assist_problem(obj, task, hcm)
    policy = built.start(problem, np.random.default_rng(seed))
    session_id = store.create(
        object=obj.name, object_source=source if object_text is not None else obj.name, object_yaml=object_text,
        task=str(task), planner=planner, planner_options=json.loads(json.dumps(options, default=json_value)),
        planner_settings=_settings(built), causal_model=causal_model_json(hcm), initial_belief=policy_belief(policy),
        seed=seed,
    )
    return AssistSession(store, session_id, planner=built)


