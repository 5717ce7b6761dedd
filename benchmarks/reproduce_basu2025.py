"""Reproduce the POMCP numbers of Basu et al. (2025) (docs/design.md#reference-numbers) with ``pomcp`` and ``pomcp+hcm``.

For every cell (object × task) it runs both planners — troubleshooting: ``--runs`` episodes
per fault location, averaged over the faults; assembly: ``--runs`` episodes — and prints our
mean ± standard error beside theirs in their reward units (−1 a step, −10 a repeat, +A at
the end) and in percent of their maximum, with the closed-form greedy (expert model, α) and
random references.

The toilet: their 38.71 came from a troubleshooting causal model that is not published
and left out four faults (Tank–Handle, Tank–Flapper, Float–Supply_line, Float). With the
fault list as the model (our expert model) expect about 47–48; the extra row
``toilet*`` uses the fault list without those four, which should land near 38.7.

    .venv/bin/python benchmarks/reproduce_basu2025.py --runs 50            # the target (slow)
    .venv/bin/python benchmarks/reproduce_basu2025.py --runs 5 --objects wall_lamp desk_lamp
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from causalplan.objects import CausalModel, Task, load_object
from causalplan.planners import expected_task_reward, run_episode
from causalplan.planners.closed_form import expected_reward
from causalplan.planners.pomcp import pomcp_hcm_planner, pomcp_planner
from causalplan.pomdp import make_problems

#: The authors' data (not needed here: the expert models ship in the object catalogue).
BASU2025 = Path(__file__).resolve().parents[1].parent / "shared" / "basu2025"

#: docs/design.md#reference-numbers: (object, task) -> (their max, no prior, expert HCM prior), their reward units.
REFERENCE: dict[tuple[str, str], tuple[int, float | None, float | None]] = {
    ("wall_lamp", "troubleshooting"): (9, 4.69, 7.76),
    ("flashlight", "troubleshooting"): (9, 4.52, 6.10),
    ("kerosene_lamp", "troubleshooting"): (14, 6.79, 10.50),
    ("desk_lamp", "troubleshooting"): (20, 9.68, 16.77),
    ("sink", "troubleshooting"): (35, 16.50, 30.43),
    ("toilet", "troubleshooting"): (54, 26.91, 38.71),
    ("bicycle", "troubleshooting"): (77, None, 69.27),
    ("wall_lamp", "assembly"): (3, 0.75, 3.00),
    ("desk_lamp", "assembly"): (10, 1.68, 4.25),
    ("flashlight", "assembly"): (2, 0.37, 1.01),
    ("kerosene_lamp", "assembly"): (6, 1.15, 1.70),
}
TOILET_UNMODELLED = ("Tank-Handle", "Tank-Flapper", "Float-Supply_line", "Float")


@dataclass
class Cell:
    object: str
    task: str
    planner: str
    runs: int
    mean: float
    se: float
    max: float
    theirs: float | None
    greedy: float
    random: float
    seconds: float
    variant: str = ""

    @property
    def z(self) -> float | None:
        if self.theirs is None:
            return None
        return (self.mean - self.theirs) / self.se if self.se > 0 else (0.0 if self.mean == self.theirs else math.inf)


def run_cell(
    obj_name: str,
    task: str,
    planner_name: str,
    runs: int,
    sims: int,
    mode: str,
    seed: int,
    causal_model: CausalModel | None = None,
    variant: str = "",
) -> Cell:
    obj = load_object(obj_name)
    problems = make_problems(obj, task, causal_model=causal_model) if causal_model else make_problems(obj, task)
    factory = pomcp_hcm_planner if planner_name == "pomcp+hcm" else pomcp_planner
    planner = factory(simulations=sims, mode=mode)
    per_fault: list[list[int]] = []
    ss = np.random.SeedSequence([seed, len(obj_name), len(planner_name)])
    started = time.perf_counter()
    for p, child in zip(problems, ss.spawn(len(problems)), strict=True):
        rewards = []
        for r_ss in child.spawn(runs):
            rewards.append(run_episode(p, planner, rng=np.random.default_rng(r_ss)).basu_reward)
        per_fault.append(rewards)
    seconds = time.perf_counter() - started
    # mean over faults of per-fault means; SE from the per-fault variances (equal runs per fault)
    means = [float(np.mean(r)) for r in per_fault]
    var = [float(np.var(r, ddof=1)) if len(r) > 1 else 0.0 for r in per_fault]
    k = len(per_fault)
    mean = float(np.mean(means))
    se = math.sqrt(sum(v / runs for v in var)) / k
    prior = "hcm" if planner_name == "pomcp+hcm" else "none"
    key = (obj_name, task)
    their_max, their_none, their_hcm = REFERENCE.get(key, (problems[0].basu_max_reward, None, None))
    theirs = their_hcm if prior == "hcm" else their_none
    if variant:
        theirs = their_hcm
    if causal_model is not None:
        greedy = float(np.mean([expected_reward(p, "hcm").basu_reward for p in problems]))
    else:
        greedy = expected_task_reward(obj, task, "hcm").basu_reward
    random = expected_task_reward(obj, task, "none").basu_reward
    return Cell(obj_name, task, planner_name, runs * k, mean, se, float(their_max), theirs, greedy, random, seconds, variant)


def toilet_without_four() -> CausalModel:
    obj = load_object("toilet")
    expert = obj.causal_model(Task.TROUBLESHOOTING)
    drop = {obj.parse_attribute(a) for a in TOILET_UNMODELLED}
    return CausalModel.from_attributes("fault list without 4", Task.TROUBLESHOOTING, expert.attributes - drop)


def fmt(x: float | None, m: float) -> str:
    return "     –        " if x is None else f"{x:6.2f} ({100 * x / m:5.1f}%)"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--runs", type=int, default=5, help="episodes per fault (troubleshooting) / per cell (assembly)")
    ap.add_argument("--assembly-runs", type=int, default=None, help="episodes per assembly cell (default: --runs)")
    ap.add_argument("--sims", type=int, default=16384)
    ap.add_argument("--objects", nargs="*", default=None)
    ap.add_argument("--tasks", nargs="*", default=["troubleshooting", "assembly"])
    ap.add_argument("--planners", nargs="*", default=["pomcp", "pomcp+hcm"])
    ap.add_argument("--mode", default="faithful", choices=["faithful", "corrected"])
    ap.add_argument("--seed", type=int, default=2025)
    ap.add_argument("--no-toilet-variant", action="store_true", help="skip the toilet row without the four faults")
    ap.add_argument("--json", type=Path, default=None, help="also write the rows to this JSON file")
    args = ap.parse_args(argv)

    cells = [k for k in REFERENCE if k[1] in args.tasks and (not args.objects or k[0] in args.objects)]
    print(f"POMCP ({args.mode}), {args.sims} simulations/step; their reward units; mean ± SE (z = (ours-theirs)/SE)")
    print(
        f"{'object':14} {'task':15} {'planner':10} {'n':>5} {'ours':>22} {'theirs':>15} {'z':>6}"
        f" {'greedy':>15} {'random':>15} {'s':>7}"
    )
    rows: list[Cell] = []

    def show(c: Cell) -> None:
        z = c.z
        zs = "   –  " if z is None else f"{z:6.2f}"
        name = c.object + ("*" if c.variant else "")
        ours = f"{c.mean:6.2f} ± {c.se:4.2f} ({100 * c.mean / c.max:5.1f}%)"
        print(
            f"{name:14} {c.task:15} {c.planner:10} {c.runs:5d} {ours:>22} {fmt(c.theirs, c.max):>15} {zs}"
            f" {fmt(c.greedy, c.max):>15} {fmt(c.random, c.max):>15} {c.seconds:7.1f}",
            flush=True,
        )
        rows.append(c)

    for obj_name, task in cells:
        runs = args.runs if task == "troubleshooting" else (args.assembly_runs or args.runs)
        for planner_name in args.planners:
            if REFERENCE[(obj_name, task)][1 if planner_name == "pomcp" else 2] is None:
                continue  # bicycle: only their HCM rerun exists
            show(run_cell(obj_name, task, planner_name, runs, args.sims, args.mode, args.seed))
        if obj_name == "toilet" and task == "troubleshooting" and "pomcp+hcm" in args.planners and not args.no_toilet_variant:
            show(
                run_cell(
                    obj_name,
                    task,
                    "pomcp+hcm",
                    runs,
                    args.sims,
                    args.mode,
                    args.seed,
                    causal_model=toilet_without_four(),
                    variant="model without 4 faults",
                )
            )
    print("toilet*: the fault list without Tank-Handle, Tank-Flapper, Float-Supply_line, Float as the model")
    print("pomcp rows: with the uninformative prior the untried attributes stay exchangeable, so the expected")
    print("reward of pomcp (theirs and ours) is exactly the random column; it is the sharper reference there.")
    print("bicycle: their number is from 2 runs per fault (30 episodes), so its own SE is about 5x ours.")
    if args.json:
        args.json.write_text(json.dumps([c.__dict__ | {"z": c.z} for c in rows], indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
