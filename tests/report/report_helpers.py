"""A small stored experiment for the report tests."""

from __future__ import annotations

from pathlib import Path

import yaml

from causalplan.experiments import load_config, run_experiment

CONFIG = {
    "name": "rep",
    "objects": ["wall_lamp", "flashlight", "desk_lamp"],
    "tasks": ["assembly", "troubleshooting"],
    "planners": [
        {"name": "greedy", "label": "greedy+hcm"},
        {"name": "greedy", "label": "greedy", "options": {"prior": "none"}},
        {"name": "random"},
        {"name": "oracle"},
    ],
    "runs": 3,
    "seed": 3,
    "comparisons": [["greedy+hcm", "greedy"]],
}


def make_store(folder: Path, store: str | Path | None = None, **fields: object) -> str | Path:
    """The experiment of :data:`CONFIG` (``fields`` changed) run into ``store`` (default ``folder/rep.sqlite``)."""
    folder.mkdir(parents=True, exist_ok=True)
    config = folder / "rep.yaml"
    config.write_text(yaml.safe_dump({**CONFIG, **fields}, sort_keys=False), encoding="utf-8")
    store = folder / "rep.sqlite" if store is None else store
    run_experiment(load_config(config), store, workers=1, progress=False)
    return store


#: A store of every kind of row the report aggregates: several planners (an evolving one, LLM planners with a
#: scripted LLM at two values of k), two objects, both tasks, two faults, the causal-model, α and β axes, and the
#: scripted answers of every failure class (``tests/fixtures/failure_answers.json``).
MIXED_CONFIG = {
    "name": "mixed",
    "objects": ["wall_lamp", "flashlight"],
    "tasks": ["assembly", "troubleshooting"],
    "faults": 2,
    "runs": 2,
    "seed": 5,
    "causal_model": ["expert", "none"],
    "alpha": [0.7, 0.9],
    "beta": [0.3, 0.7],
    "comparisons": [["greedy+hcm", "greedy"], ["llm+hcm", "llm"]],
}


def make_mixed_store(folder: Path, store: str | Path | None = None) -> str | Path:
    """The store of :data:`MIXED_CONFIG` (its LLM answers scripted from the failure fixture): deterministic."""
    import json

    fixtures = Path(__file__).resolve().parents[1] / "fixtures"
    answers = [a["text"] for a in json.loads((fixtures / "failure_answers.json").read_text(encoding="utf-8"))["llm"]]
    folder.mkdir(parents=True, exist_ok=True)
    script = folder / "answers.json"
    script.write_text(json.dumps(answers), encoding="utf-8")
    llm = f"scripted:{script}"
    planners = [
        {"name": "greedy", "label": "greedy+hcm"},
        {"name": "greedy", "label": "greedy", "options": {"prior": "none"}},
        {"name": "greedy", "label": "evolving", "options": {"evolve": True}},
        {"name": "random"},
        {"name": "llm", "options": {"llm": llm}},
        {"name": "llm", "label": "llm k=2", "options": {"llm": llm, "samples": 2, "selection": "vote"}},
        {"name": "llm+hcm", "options": {"llm": llm}},
    ]
    return make_store(folder, store, **MIXED_CONFIG, planners=planners)
