"""Speed of the compiled POMCP: simulations per second and seconds per episode (single core).

Cases (16,384 simulations per step by default): wall-lamp and bicycle troubleshooting
(``pomcp+hcm``, every fault; mean and range over the faults) and desk-lamp assembly. The
first call pays numba's compilation (or loads it from the on-disk cache): that time is
reported on its own line and excluded from the figures. Wall and CPU (process) time are
both shown: the machine may be shared, and CPU time is the less noisy of the two.

Targets: the authors' C++ built with ``g++ -O2`` takes ~0.09 s per wall-lamp troubleshooting
episode and ~5 s per bicycle troubleshooting episode (1.7–7.4 s over the 15 faults), measured
alone on one of these 2-core machines (docs/design.md#pomcp); the C++ multiple printed is that
figure over our CPU seconds per episode.

``--against REF`` pairs the kernel of a git revision (``src/causalplan/planners/pomcp/_kernel.py``
at REF, loaded beside this one) with today's: every episode is played by both, in alternating
order, in this process, so the printed ratio of CPU seconds does not depend on how loaded the
machine was over the run; it also checks that both played the same actions.

    .venv/bin/python benchmarks/pomcp_speed.py
    .venv/bin/python benchmarks/pomcp_speed.py --runs 3 --planner pomcp
    .venv/bin/python benchmarks/pomcp_speed.py --no-cold --runs 2 --cases bicycle:troubleshooting --against main
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from types import ModuleType

import numpy as np

from causalplan.objects import load_object
from causalplan.planners import run_episode
from causalplan.planners.pomcp import planner as pomcp_planner_module
from causalplan.planners.pomcp import pomcp_hcm_planner, pomcp_planner
from causalplan.pomdp import make_problems

CASES = [("wall_lamp", "troubleshooting"), ("bicycle", "troubleshooting"), ("desk_lamp", "assembly")]
#: The authors' C++ (g++ -O2), seconds per episode at 16,384 simulations per step, one core of this machine.
CPP_S_PER_EPISODE = {("wall_lamp", "troubleshooting"): 0.09, ("bicycle", "troubleshooting"): 5.0}
KERNEL = "src/causalplan/planners/pomcp/_kernel.py"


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


def kernel_at(ref: str, folder: Path) -> ModuleType:
    """The POMCP kernel module as it is at git revision ``ref``, imported from ``folder`` (numba caches it there)."""
    root = Path(__file__).resolve().parents[1]
    text = subprocess.run(["git", "show", f"{ref}:{KERNEL}"], cwd=root, capture_output=True, text=True, check=True).stdout
    path = folder / "_kernel_ref.py"
    path.write_text(text)
    spec = importlib.util.spec_from_file_location("_kernel_ref", path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def paired(args: argparse.Namespace, reference: ModuleType) -> None:
    """Every episode played by the reference kernel and by today's, alternately; CPU ratio and the C++ multiple."""
    factory = pomcp_hcm_planner if args.planner == "pomcp+hcm" else pomcp_planner
    planner = factory(simulations=args.sims, mode=args.mode)
    today = pomcp_planner_module._kernel
    kernels = {"reference": reference, "today": today}
    for kernel in kernels.values():  # compile (or load) both before the clock
        pomcp_planner_module._kernel = kernel
        run_episode(make_problems(load_object("wall_lamp"), "troubleshooting")[0], factory(simulations=16), seed=0)
    cases = [tuple(c.split(":")) for c in args.cases] if args.cases else CASES
    print(f"paired: {args.against} vs today, {args.planner} ({args.mode}), {args.sims} simulations/step, "
          f"{args.runs} runs per fault")
    try:
        for obj_name, task in cases:
            problems = make_problems(load_object(obj_name), task)
            cpu = {"reference": 0.0, "today": 0.0}
            episodes = same = 0
            for i, p in enumerate(problems):
                for r in range(args.runs):
                    order = ["reference", "today"] if (i + r) % 2 == 0 else ["today", "reference"]
                    played = {}
                    for name in order:
                        pomcp_planner_module._kernel = kernels[name]
                        c0 = time.process_time()
                        res = run_episode(p, planner, seed=1000 * i + r)
                        cpu[name] += time.process_time() - c0
                        played[name] = [(s.action, s.info.model_dump()) for s in res.steps]
                    episodes += 1
                    same += played["reference"] == played["today"]
            ref_s, new_s = cpu["reference"] / episodes, cpu["today"] / episodes
            line = (f"{obj_name:10} {task:15} episodes={episodes:3d} same play {same}/{episodes}  CPU s/episode "
                    f"{args.against} {ref_s:.3f}  today {new_s:.3f}  ratio {ref_s / new_s:.2f}×")
            cpp = CPP_S_PER_EPISODE.get((obj_name, task))
            if cpp is not None and args.sims == 16384:
                line += f"  C++ multiple: {args.against} {cpp / ref_s:.2f}×, today {cpp / new_s:.2f}×"
            print(line, flush=True)
    finally:
        pomcp_planner_module._kernel = today


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sims", type=int, default=16384)
    ap.add_argument("--runs", type=int, default=5, help="episodes per fault (per case for assembly)")
    ap.add_argument("--planner", default="pomcp+hcm", choices=["pomcp", "pomcp+hcm"])
    ap.add_argument("--mode", default="faithful", choices=["faithful", "corrected"])
    ap.add_argument("--cases", nargs="*", default=None, help="e.g. wall_lamp:troubleshooting")
    ap.add_argument("--no-cold", action="store_true", help="skip the cold-compile measurement")
    ap.add_argument("--against", default=None, metavar="REF", help="pair with the kernel at this git revision")
    args = ap.parse_args(argv)
    if args.against:
        print(f"load: {os.getloadavg()[0]:.2f} {os.getloadavg()[1]:.2f} {os.getloadavg()[2]:.2f} (1, 5, 15 min)")
        with tempfile.TemporaryDirectory() as folder:
            paired(args, kernel_at(args.against, Path(folder)))
        return 0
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
