"""Basu et al. (2025)'s crowd experiment: pomcp+hcm from every participant's causal model.

For each of the four lamps and both tasks it plays ``pomcp+hcm`` (faithful mode, their C++'s
behaviour) from the causal model of every published participant — troubleshooting:
``--runs-per-fault`` episodes per fault location and participant; assembly:
``--runs-per-participant`` episodes per participant — and prints the mean ``basu_reward`` over
participants (each participant's mean first) ± its standard error, beside the expert model's
mean ± SE over the same number of episodes, in Basu et al.'s units (−1 a step, −10 a repeat,
+A at the end; the maximum is A − k). A blank line of a published file is a participant with
an empty model (flashlight assembly line 84), as the authors count it.

The participants' files are read from the authors' data folder (``--data-dir``, else
``$CAUSALPLAN_BASU2025_DIR``, else ../shared/basu2025). The defaults (16,384 simulations,
2 runs per fault, 4 per participant, every participant: about 6,400 episodes) finish within
30 minutes on 2 cores: ``--participants 20`` (168 participant jobs, 1,344 episodes) took 184 s
of wall time on 2 cores shared with other work (load average 6), which extrapolates to about
15 minutes for all 100 participants (about 25 minutes at load average 12, from a
``--participants 5`` run of 88 s). ``--participants N`` samples N of them (seeded) for a quick look.

    .venv/bin/python benchmarks/crowd_basu2025.py                          # the default run
    .venv/bin/python benchmarks/crowd_basu2025.py --participants 10 --simulations 4096 --objects wall_lamp
"""

from __future__ import annotations

import argparse
import concurrent.futures as cf
import math
import os
import time
from dataclasses import dataclass

import numpy as np

from causalplan.objects import Task, load_object, resolve_causal_models
from causalplan.objects.sources import sample_participants
from causalplan.planners import run_episode
from causalplan.planners.pomcp import pomcp_hcm_planner
from causalplan.pomdp import make_problems

LAMPS = ("wall_lamp", "desk_lamp", "flashlight", "kerosene_lamp")


@dataclass
class Job:
    object: str
    task: str
    model: str  # crowd#K or expert
    runs: int
    simulations: int
    seed: int
    data_dir: str | None


def play(job: Job) -> tuple[str, str, str, list[int], float]:
    """One participant (or the expert): the basu_reward of its episodes (every fault × runs)."""
    obj = load_object(job.object)
    (model,) = resolve_causal_models(obj, job.task, job.model, data_dir=job.data_dir)
    planner = pomcp_hcm_planner(simulations=job.simulations, mode="faithful")
    rewards = []
    t0 = time.perf_counter()
    for k, problem in enumerate(make_problems(obj, job.task, None, model)):
        for run in range(job.runs):
            rewards.append(run_episode(problem, planner, seed=job.seed + 1000 * k + run).basu_reward)
    return job.object, job.task, job.model, rewards, time.perf_counter() - t0


def mean_se(values: list[float]) -> tuple[float, float]:
    x = np.asarray(values, dtype=float)
    return float(x.mean()), (float(x.std(ddof=1)) / math.sqrt(len(x)) if len(x) > 1 else math.nan)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--objects", nargs="+", default=list(LAMPS), choices=LAMPS)
    ap.add_argument("--tasks", nargs="+", default=["troubleshooting", "assembly"], choices=["troubleshooting", "assembly"])
    ap.add_argument("--runs-per-fault", type=int, default=2, help="troubleshooting episodes per fault and participant")
    ap.add_argument("--runs-per-participant", type=int, default=4, help="assembly episodes per participant")
    ap.add_argument("--participants", type=int, default=None, help="sample this many participants (default: all)")
    ap.add_argument("--simulations", type=int, default=16384, help="POMCP simulations per step (Basu et al.: 16,384)")
    ap.add_argument("--workers", type=int, default=min(2, os.cpu_count() or 1))
    ap.add_argument("--seed", type=int, default=2025)
    ap.add_argument("--data-dir", default=None)
    args = ap.parse_args(argv)
    print(f"pomcp+hcm (faithful), {args.simulations:,} simulations; {os.cpu_count()} CPUs, {args.workers} workers, "
          f"load average {os.getloadavg()[0]:.2f}")
    jobs: list[Job] = []
    for name in args.objects:
        obj = load_object(name)
        for task in args.tasks:
            runs = args.runs_per_fault if task == "troubleshooting" else args.runs_per_participant
            crowd = [m.name for m in resolve_causal_models(obj, Task(task), "crowd", data_dir=args.data_dir)]
            if args.participants is not None and args.participants < len(crowd):
                crowd = [crowd[k - 1] for k in sample_participants(len(crowd), args.participants, args.seed)]
            jobs += [Job(name, task, m, runs, args.simulations, args.seed, args.data_dir) for m in ["expert", *crowd]]
    started = time.perf_counter()
    results: dict[tuple[str, str], dict[str, list[int]]] = {}
    busy = 0.0
    with cf.ProcessPoolExecutor(args.workers) as pool:
        for obj_name, task, model, rewards, seconds in pool.map(play, jobs, chunksize=1):
            results.setdefault((obj_name, task), {})[model] = rewards
            busy += seconds
    wall = time.perf_counter() - started
    print("\nbasu_reward (their units); crowd: mean over participants of each one's mean, ± SE over participants;"
          " expert: mean ± SE over its episodes")
    print(f"{'object':14s} {'task':16s} {'max':>4s} {'participants':>12s} {'crowd mean ± SE':>16s} {'expert ± SE':>15s}"
          f" {'episodes':>9s}")
    for (obj_name, task), by_model in results.items():
        problem = make_problems(load_object(obj_name), task)[0]
        crowd = [float(np.mean(r)) for name, r in by_model.items() if name != "expert"]
        c_mean, c_se = mean_se(crowd)
        e_mean, e_se = mean_se([float(x) for x in by_model["expert"]])
        print(f"{obj_name:14s} {task:16s} {problem.basu_max_reward:4d} {len(crowd):12d} {c_mean:9.2f} ± {c_se:5.2f} "
              f"{e_mean:8.2f} ± {e_se:5.2f} {sum(len(r) for r in by_model.values()):8d}")
    print(f"\nwall {wall:.0f} s, Σ episode time {busy:.0f} s, {len(jobs)} participant jobs; "
          f"load average at the end {os.getloadavg()[0]:.2f} (2 cores shared with other work inflate the wall time)")


if __name__ == "__main__":
    main()
