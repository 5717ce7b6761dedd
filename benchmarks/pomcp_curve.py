"""Mean reward of ``pomcp+hcm`` on desk-lamp troubleshooting against simulations per step.

Budgets 1k, 4k, 16k and 64k simulations per step (``--sims`` to change), every fault,
``--runs`` episodes per fault; printed beside the closed-form greedy ceiling on the expert
model (17 of 20 in Basu et al. units) and random play (10). Greedy on a correct prior is
Bayes-optimal for one fault, so POMCP can approach the ceiling but not beat it on average.

    .venv/bin/python benchmarks/pomcp_curve.py --runs 20
"""

from __future__ import annotations

import argparse
import math
import sys
import time

import numpy as np

from causalplan.objects import load_object
from causalplan.planners import expected_task_reward, run_episode
from causalplan.planners.pomcp import pomcp_hcm_planner
from causalplan.pomdp import make_problems


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sims", type=int, nargs="*", default=[1024, 4096, 16384, 65536])
    ap.add_argument("--runs", type=int, default=20, help="episodes per fault")
    ap.add_argument("--object", default="desk_lamp")
    ap.add_argument("--mode", default="faithful", choices=["faithful", "corrected"])
    ap.add_argument("--seed", type=int, default=7)
    args = ap.parse_args(argv)
    obj = load_object(args.object)
    problems = make_problems(obj, "troubleshooting")
    greedy = expected_task_reward(obj, "troubleshooting", "hcm")
    random = expected_task_reward(obj, "troubleshooting", "none")
    mx = greedy.basu_max_reward
    print(
        f"{args.object} troubleshooting, pomcp+hcm ({args.mode}), {args.runs} runs x {len(problems)} faults; "
        f"their units (max {mx:.0f})"
    )
    print(
        f"greedy ceiling {greedy.basu_reward:.2f} ({100 * greedy.basu_reward / mx:.1f}%), "
        f"random {random.basu_reward:.2f} ({100 * random.basu_reward / mx:.1f}%)"
    )
    for sims in args.sims:
        planner = pomcp_hcm_planner(simulations=sims, mode=args.mode)
        ss = np.random.SeedSequence([args.seed, sims])
        t0 = time.perf_counter()
        means, var = [], []
        for p, child in zip(problems, ss.spawn(len(problems)), strict=True):
            r = [run_episode(p, planner, rng=np.random.default_rng(c)).basu_reward for c in child.spawn(args.runs)]
            means.append(float(np.mean(r)))
            var.append(float(np.var(r, ddof=1)) if len(r) > 1 else 0.0)
        mean = float(np.mean(means))
        se = math.sqrt(sum(v / args.runs for v in var)) / len(problems)
        print(
            f"{sims:6d} sims/step: {mean:6.2f} ± {se:4.2f} ({100 * mean / mx:5.1f}%)  "
            f"gap to greedy {greedy.basu_reward - mean:5.2f}  [{time.perf_counter() - t0:6.1f} s]",
            flush=True,
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
