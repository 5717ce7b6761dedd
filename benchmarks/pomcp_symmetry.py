"""Is POMCP without a prior order-free? It should be: its expected reward is then the random planner's.

With the uninformative prior every untried attribute is exchangeable, so the order in which
``pomcp`` acts on them, while every observation fails, must be a uniformly random
permutation; an episode with fault f ends at f's position in that permutation (the same seed
gives the same order until the fault is found). This plays the whole permutation for each seed
(every observation a failure) and prints the mean position of the object's fault locations
(expected (A + 1) / 2), the matching reward in Basu et al.'s units (A - position) beside the
exact random value, and the correlation between attribute index and mean position.

    .venv/bin/python benchmarks/pomcp_symmetry.py --object toilet --seeds 60
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np

from causalplan import load_object, make_planner
from causalplan.pomdp import make_problems
from causalplan.pomdp.problem import StepOutcome

FAILURE = StepOutcome(observation=False, kind="new", terminal=False, truncated=False, reward=-1, basu_reward=-1)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--object", default="toilet")
    ap.add_argument("--seeds", type=int, default=60)
    ap.add_argument("--sims", type=int, default=16384)
    ap.add_argument("--mode", default="faithful", choices=["faithful", "corrected"])
    args = ap.parse_args()
    obj = load_object(args.object)
    planner = make_planner("pomcp", simulations=args.sims, mode=args.mode)
    problem = make_problems(obj, "troubleshooting")[0]
    n = problem.n_actions
    position = np.zeros((args.seeds, n))
    started = time.process_time()
    for s in range(args.seeds):
        policy = planner.start(problem, np.random.default_rng(20_000 + s))
        for k in range(n - 1):
            decision = policy.decide([])
            assert decision.action.attribute is not None
            position[s, problem.attribute_index[decision.action.attribute]] = k + 1
            policy.observe(decision, FAILURE)
        position[s, position[s] == 0] = n
    faults = [problem.attribute_index[f] for f in obj.faults]
    fault_pos = position[:, faults]
    mean = float(fault_pos.mean())
    se = float(fault_pos.std(ddof=1) / np.sqrt(fault_pos.size))
    corr = float(np.corrcoef(np.arange(n), position.mean(0))[0, 1])
    print(f"{args.object} troubleshooting, pomcp ({args.mode}), {args.sims} sims/step, {args.seeds} seeds "
          f"[{time.process_time() - started:.0f} s CPU]")
    print(f"mean position of the {len(faults)} fault locations: {mean:.2f} ± {se:.2f} (uniform: {(n + 1) / 2:.1f})")
    print(f"reward in Basu et al. units: {n - mean:.2f} (random, exact: {n - (n + 1) / 2:.2f})")
    print(f"correlation of attribute index with mean position: {corr:+.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
