"""Fixtures for the report tests: stored experiments shared by the session."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml
from report_helpers import make_store

from causalplan.experiments import load_config, run_experiment

FIXTURES = Path(__file__).resolve().parents[1] / "fixtures"
FAILURE_ANSWERS = json.loads((FIXTURES / "failure_answers.json").read_text(encoding="utf-8"))


@pytest.fixture(scope="session")
def report_store(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return make_store(tmp_path_factory.mktemp("report-store"))


@pytest.fixture(scope="session")
def llm_store(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Scripted LLM planners (every failure class) and greedy on two wall-lamp faults, one run each:
    a failure table, LLM decision logs, and cells of two episodes whose t intervals leave the possible range."""
    folder = tmp_path_factory.mktemp("failures")
    answers = folder / "answers.json"
    answers.write_text(json.dumps([a["text"] for a in FAILURE_ANSWERS["llm"]]), encoding="utf-8")
    config = {
        "name": "fail", "objects": ["wall_lamp"], "tasks": ["troubleshooting"], "runs": 1, "seed": 1, "faults": 2,
        "planners": [{"name": "llm", "options": {"llm": f"scripted:{answers}"}},
                     {"name": "llm+hcm", "options": {"llm": f"scripted:{answers}"}}, {"name": "greedy"}],
    }
    path = folder / "fail.yaml"
    path.write_text(yaml.safe_dump(config), encoding="utf-8")
    store = folder / "fail.sqlite"
    run_experiment(load_config(path), store, workers=1, progress=False)
    return store
