"""The grid with the real planners: POMCP (numba) and llm+hcm on the embedded SmolLM2 model."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest
from experiment_helpers import first_difference, snapshot, write_config

from causalplan.experiments import Store, load_config, run_experiment

pytestmark = pytest.mark.slow


def _need(module: str) -> None:
    if importlib.util.find_spec(module) is None:
        pytest.skip(f"{module} does not exist yet")


def test_pomcp_and_llm_hcm_through_the_grid(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    _need("causalplan.planners.pomcp")
    _need("causalplan.planners.hybrid")
    pytest.importorskip("llama_cpp", reason="the embedded model needs llama-cpp-python")
    monkeypatch.setenv("CAUSALPLAN_CACHE_DIR", str(tmp_path / "llm-cache"))
    config = write_config(
        tmp_path / "real.yaml",
        objects=["wall_lamp"],
        tasks=["troubleshooting"],
        faults={"wall_lamp": ["Lightbulb"]},
        planners=[
            {"name": "pomcp", "options": {"simulations": 64}},
            {"name": "pomcp+hcm", "options": {"simulations": 64}},
            {"name": "llm+hcm", "options": {"llm": "smollm2", "cache": False}},
        ],
        runs=1,
    )
    exp = load_config(config)
    assert next(p for p in exp.planners if p.name == "pomcp+hcm").options == {"simulations": 64, "alpha": 0.9}
    assert next(p for p in exp.planners if p.name == "llm+hcm").options["beta"] == 0.7
    pool = run_experiment(exp, tmp_path / "pool.sqlite", workers=2, progress=False)
    assert pool.played == 3 and pool.prompt_tokens > 0 and pool.completion_tokens > 0 and pool.llm_s > 0
    rows = {r["planner_label"]: r for r in Store(tmp_path / "pool.sqlite").episodes()}
    hybrid = rows["llm+hcm"]
    assert hybrid["prompt_tokens"] == sum(s["info"]["llm"]["prompt_tokens"] for s in hybrid["trajectory"])
    assert all(s["info"]["case"] in (1, 2, 3) for s in hybrid["trajectory"])
    assert hybrid["planner_settings"]["llm"] == "smollm2"

    inline = run_experiment(load_config(config), tmp_path / "inline.sqlite", workers=1, progress=False)
    assert inline.played == 3
    a, b = snapshot(tmp_path / "pool.sqlite"), snapshot(tmp_path / "inline.sqlite")
    pomcp_a, pomcp_b = [r for r in a if r["planner"] != "llm+hcm"], [r for r in b if r["planner"] != "llm+hcm"]
    assert pomcp_a == pomcp_b, first_difference(pomcp_a, pomcp_b)
    # the LLM's answers too: same seed, same sample, whichever process ran it
    assert [r["trajectory"] for r in a if r["planner"] == "llm+hcm"] == [
        r["trajectory"] for r in b if r["planner"] == "llm+hcm"
    ]
