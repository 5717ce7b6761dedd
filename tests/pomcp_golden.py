"""Golden POMCP traces: every case's actions, observations and decision logs, as played by the search before its
speed-ups (commit 9c01313 of main). The compiled kernel may get faster but must play exactly these.

    .venv/bin/python tests/pomcp_golden.py   # rewrites tests/golden/pomcp_traces.json: only when the
                                             # search is meant to play differently (say why in the commit)
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

from causalplan.objects import load_object
from causalplan.planners import run_episode
from causalplan.planners.pomcp import pomcp_hcm_planner, pomcp_planner
from causalplan.pomdp import make_problems

GOLDEN = Path(__file__).resolve().parent / "golden" / "pomcp_traces.json"

#: (object, task, planner, options, problem indices, seeds): both priors and modes, both tasks, the
#: bicycle's 78 actions (many ties at fresh nodes), a short horizon (rollouts cut), expansion after 2
#: visits, no transforms (particles run out: random finish), failures checked.
CASES: list[tuple[str, str, str, dict[str, Any], list[int], list[int]]] = [
    ("bicycle", "troubleshooting", "pomcp+hcm", {"simulations": 1024}, [0, 7, 14], [1, 2]),
    ("bicycle", "troubleshooting", "pomcp", {"simulations": 512}, [3], [1]),
    ("bicycle", "assembly", "pomcp+hcm", {"simulations": 512}, [0], [1]),
    ("wall_lamp", "troubleshooting", "pomcp+hcm", {"simulations": 2048}, [0, 1, 2], [1, 2]),
    ("wall_lamp", "assembly", "pomcp", {"simulations": 1024, "mode": "corrected"}, [0], [1, 2]),
    ("desk_lamp", "troubleshooting", "pomcp", {"simulations": 1024, "mode": "corrected"}, [0, 2], [3]),
    ("desk_lamp", "assembly", "pomcp+hcm", {"simulations": 1024, "check": "all"}, [0], [4]),
    ("kerosene_lamp", "troubleshooting", "pomcp+hcm", {"simulations": 768, "horizon": 4}, [1], [5]),
    ("flashlight", "assembly", "pomcp", {"simulations": 768, "expand_count": 2, "exploration": 2.0}, [0], [6]),
    ("flashlight", "troubleshooting", "pomcp", {"simulations": 256, "transforms": 0}, [0, 1], [7]),
    ("desk_lamp", "troubleshooting", "pomcp", {"simulations": 4, "transforms": 0}, [0, 1, 2, 3], [8, 9]),
    ("kerosene_lamp", "assembly", "pomcp+hcm", {"simulations": 1024, "exploration": 0.0}, [0], [10, 11]),
    ("bicycle", "troubleshooting", "pomcp", {"simulations": 2048, "exploration": 0.25, "start_particles": 1}, [9], [12]),
]


def case_id(case: tuple[Any, ...]) -> str:
    obj, task, planner, options, _, _ = case
    opts = ",".join(f"{k}={v}" for k, v in sorted(options.items()))
    return f"{obj}:{task}:{planner}:{opts}"


def traces(case: tuple[str, str, str, dict[str, Any], list[int], list[int]]) -> list[dict[str, Any]]:
    obj, task, planner_name, options, indices, seeds = case
    factory = pomcp_hcm_planner if planner_name == "pomcp+hcm" else pomcp_planner
    planner = factory(**options)
    problems = make_problems(load_object(obj), task)
    out = []
    for i in indices:
        for seed in seeds:
            result = run_episode(problems[i], planner, seed=seed)
            out.append({
                "problem": i,
                "seed": seed,
                "steps": [[s.action, s.observation, s.basu_reward, s.info.model_dump(mode="json")] for s in result.steps],
            })
    return out


def generate() -> dict[str, Any]:
    return {case_id(c): traces(c) for c in CASES}


if __name__ == "__main__":
    GOLDEN.write_text(json.dumps(generate(), indent=0, sort_keys=True) + "\n")
    print(f"wrote {GOLDEN}")
    sys.exit(0)
