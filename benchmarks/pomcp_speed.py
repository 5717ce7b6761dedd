"""Speed of the compiled POMCP: simulations per second and seconds per episode (single core).

Cases (16,384 simulations per step by default): wall-lamp and bicycle troubleshooting
(``pomcp+hcm``, every fault; mean and range over the faults) and desk-lamp assembly. The
first call pays numba's compilation (or loads it from the on-disk cache): that time is
reported on its own line and excluded from the figures. Wall and CPU (process) time are
both shown: the machine may be shared, and CPU time is the less noisy of the two.

Targets (issue 5): the authors' C++ built with ``g++ -O2`` takes ~0.09 s per wall-lamp
troubleshooting episode and ~5 s per bicycle troubleshooting episode (1.7–7.4 s over the
15 faults).

    .venv/bin/python benchmarks/pomcp_speed.py
    .venv/bin/python benchmarks/pomcp_speed.py --runs 3 --planner pomcp
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from causalplan.objects import load_object
from causalplan.planners import run_episode
from causalplan.planners.pomcp import pomcp_hcm_planner, pomcp_planner
from causalplan.pomdp import make_problems

CASES = [("wall_lamp", "troubleshooting"), ("bicycle", "troubleshooting"), ("desk_lamp", "assembly")]


def cold_compile_seconds() -> float:
    """numba compile time of the kernel, measured in a fresh interpreter with an empty cache dir."""
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        child = (
            "import sys, time; sys.path.insert(0, sys.argv[1]); import pomcp_speed as s;"
            "t0 = time.process_time(); s.jit_warmup(); print(time.process_time() - t0)"
        )
        out = subprocess.run(
            [sys.executable, "-c", child, str(Path(__file__).resolve().parent)],
            env=env,
            capture_output=True,
            text=True,
            check=True,
        )
    return float(out.stdout.strip().splitlines()[-1])


def jit_warmup() -> tuple[float, float]:
    """Time of the first episode on a tiny budget: numba compile (or cache load) + a little work."""
    t0, c0 = time.perf_counter(), time.process_time()
    p = make_problems(load_object("wall_lamp"), "troubleshooting")[0]
    run_episode(p, pomcp_hcm_planner(simulations=16), seed=0)
    return time.perf_counter() - t0, time.process_time() - c0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sims", type=int, default=16384)
    ap.add_argument("--runs", type=int, default=5, help="episodes per fault (per case for assembly)")
    ap.add_argument("--planner", default="pomcp+hcm", choices=["pomcp", "pomcp+hcm"])
    ap.add_argument("--mode", default="faithful", choices=["faithful", "corrected"])
    ap.add_argument("--cases", nargs="*", default=None, help="e.g. wall_lamp:troubleshooting")
    ap.add_argument("--no-cold", action="store_true", help="skip the cold-compile measurement")
    args = ap.parse_args(argv)
    if not args.no_cold:
        print(f"JIT compile (fresh interpreter, empty numba cache) + first tiny episode: {cold_compile_seconds():.2f} s CPU")
    wall, cpu = jit_warmup()
    print(f"cached load (numba on-disk cache) + first tiny episode: {wall:.2f} s wall, {cpu:.2f} s CPU")
    factory = pomcp_hcm_planner if args.planner == "pomcp+hcm" else pomcp_planner
    planner = factory(simulations=args.sims, mode=args.mode)
    cases = [tuple(c.split(":")) for c in args.cases] if args.cases else CASES
    print(f"{args.planner} ({args.mode}), {args.sims} simulations/step, {args.runs} runs per fault")
    for obj_name, task in cases:
        problems = make_problems(load_object(obj_name), task)
        per_fault_wall, per_fault_cpu, steps = [], [], 0
        for i, p in enumerate(problems):
            w, c = [], []
            for r in range(args.runs):
                t0, c0 = time.perf_counter(), time.process_time()
                res = run_episode(p, planner, seed=1000 * i + r)
                w.append(time.perf_counter() - t0)
                c.append(time.process_time() - c0)
                steps += res.n_steps
            per_fault_wall.append(float(np.mean(w)))
            per_fault_cpu.append(float(np.mean(c)))
        total_cpu = sum(per_fault_cpu) * args.runs
        sims_per_s = steps * args.sims / total_cpu
        mean_w, mean_c = float(np.mean(per_fault_wall)), float(np.mean(per_fault_cpu))
        print(
            f"{obj_name:10} {task:15} faults={len(problems):2d} episodes={len(problems) * args.runs:3d} "
            f"steps/ep={steps / (len(problems) * args.runs):5.2f}  "
            f"s/episode wall {mean_w:.3f} (faults {min(per_fault_wall):.3f}–{max(per_fault_wall):.3f})  "
            f"CPU {mean_c:.3f} (faults {min(per_fault_cpu):.3f}–{max(per_fault_cpu):.3f})  "
            f"{sims_per_s / 1e3:.0f}k sims/s (CPU)",
            flush=True,
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
