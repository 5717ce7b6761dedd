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


def make_store(folder: Path, **fields: object) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    config = folder / "rep.yaml"
    config.write_text(yaml.safe_dump({**CONFIG, **fields}, sort_keys=False), encoding="utf-8")
    store = folder / "rep.sqlite"
    run_experiment(load_config(config), store, workers=1, progress=False)
    return store
