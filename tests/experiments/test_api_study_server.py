"""The API study against a real OpenAI-compatible server: ``python -m llama_cpp.server`` with the embedded model
on 127.0.0.1 (the session's ``llama_server``). A grid aimed at it from the command line stops at its call budget
(exit status 3), resumes, and pays for no request twice; every paid call carries the server's usage and model."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from causalplan.errors import BUDGET_EXIT_STATUS
from causalplan.experiments import Store

pytestmark = pytest.mark.slow


@pytest.fixture
def grid(tmp_path: Path) -> Path:
    path = tmp_path / "grid.yaml"
    path.write_text(yaml.safe_dump({"name": "server", "objects": ["wall_lamp"], "tasks": ["troubleshooting"],
                                    "planners": [{"name": "llm"}, {"name": "llm+hcm"}], "runs": 1, "seed": 3,
                                    "faults": 2}))
    return path


def test_a_grid_on_llama_cpp_server_under_a_budget(llama_server, grid, tmp_path):
    env = {**os.environ, "CAUSALPLAN_CACHE_DIR": str(tmp_path / "cache")}
    store = tmp_path / "s.sqlite"
    cmd = [sys.executable, "-m", "causalplan", "experiment", "run", str(grid), "--llm", "openai:smollm2",
           "--base-url", llama_server, "-o", "constrained=true", "-o", "max_tokens=60", "-o", "temperature=0",
           "--store", str(store), "--no-progress", "--price", "smollm2=1,2", "--llm-concurrency", "2"]
    stopped = subprocess.run([*cmd, "--max-calls", "3"], capture_output=True, text=True, env=env, timeout=900)
    assert stopped.returncode == BUDGET_EXIT_STATUS, stopped.stderr[-2000:]
    assert stopped.stderr.strip().splitlines()[-1].startswith("stopped: budget reached: ")
    st = Store(store)
    (exp,) = st.experiments()
    assert exp.id.startswith("server@smollm2~") and st.spend(exp.id).calls == 3
    done = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=900)
    assert done.returncode == 0, done.stderr[-2000:]
    assert "LLM: paid" in done.stdout
    spend = st.spend(exp.id)
    assert max(st.spend_keys(exp.id).values()) == 1  # no request paid twice, across the stop and the resume
    calls = [s.info.llm for r in st.records(exp.id) for s in r.steps]  # type: ignore[union-attr]
    paid = [c for c in calls if not c.cache_hit]
    assert len(calls) > len(paid) > 0  # the twins' first requests, at least, came from the cache
    assert all(c.server_model == "smollm2" and c.prompt_tokens > 0 and not c.usage_estimated for c in paid)
    assert spend.cost_usd == pytest.approx((spend.prompt_tokens - spend.cached_prompt_tokens) * 1e-6
                                           + spend.cached_prompt_tokens * 1e-6 + spend.completion_tokens * 2e-6)
