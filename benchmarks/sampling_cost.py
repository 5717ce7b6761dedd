"""Cost of k answers per step (option ``samples``) on the embedded model.

    .venv/bin/python benchmarks/sampling_cost.py [--steps 4] [--ks 1,2,4,8] [--object wall_lamp] [--json FILE]

Plays the ``llm`` planner (SmolLM2-135M-Instruct, schema-constrained answers, temperature 0.7, no
response cache) for ``--steps`` steps of the object's assembly at each k and prints seconds and
CPU seconds (this process, every thread) per step, and their ratios to k = 1. The k answers of a
step are k calls in turn: every sample after the first finds the prompt in the KV cache and decodes
only its answer. Each k plays the same seed, so the prompts match; one untimed warm-up step (another
seed) loads the model first. The load average is printed beside the figures: on a shared 2-core
machine the wall figures move with it, the CPU ones less so.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time

from causalplan import assembly_problem, load_object
from causalplan.planners.llm import LLMPlanner
from causalplan.planners.record import llm_calls
from causalplan.pomdp.problem import Environment


def play(k: int, steps: int, obj: str, seed: int) -> dict:
    import numpy as np

    planner = LLMPlanner(llm="smollm2", cache=False, samples=k, selection="first", temperature=0.7)
    problem = assembly_problem(load_object(obj))
    env = Environment(problem)
    policy = planner.start(problem, np.random.default_rng(seed))
    seconds, cpu, completion, prompt = [], [], 0, 0
    for _ in range(steps):
        if env.done:
            break
        t, c = time.perf_counter(), time.process_time()
        decision = policy.decide([])
        seconds.append(time.perf_counter() - t)
        cpu.append(time.process_time() - c)
        calls = llm_calls(decision.info)
        completion += sum(c.completion_tokens for c in calls)
        prompt += sum(c.prompt_tokens for c in calls)
        outcome = env.step(decision.action)
        policy.observe(decision, outcome)
    return {"k": k, "steps": len(seconds), "s_per_step": statistics.fmean(seconds), "seconds": seconds,
            "cpu_s_per_step": statistics.fmean(cpu), "load": os.getloadavg()[0],
            "completion_tokens_per_step": completion / len(seconds), "prompt_tokens_per_step": prompt / len(seconds)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--steps", type=int, default=4)
    ap.add_argument("--ks", default="1,2,4,8")
    ap.add_argument("--object", default="wall_lamp")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    ks = [int(k) for k in args.ks.split(",")]
    load = os.getloadavg()[0]
    print(f"embedded SmolLM2-135M, {args.object} assembly, {args.steps} steps per k; load average {load:.2f}")
    print(f"{'k':>3} {'s/step':>8} {'× k=1':>6} {'CPU-s/step':>10} {'× k=1':>6} {'compl/step':>10} "
          f"{'prompt/step':>11} {'load':>5}")
    rows = []
    t0 = time.perf_counter()
    play(1, 1, args.object, args.seed + 1)  # warm-up: load the model
    print(f"warm-up (model load, one step): {time.perf_counter() - t0:.1f} s")
    for k in ks:
        row = play(k, args.steps, args.object, args.seed)
        rows.append(row)
        base, cpu = rows[0]["s_per_step"], rows[0]["cpu_s_per_step"]
        print(f"{k:>3} {row['s_per_step']:>8.2f} {row['s_per_step'] / base:>6.2f} {row['cpu_s_per_step']:>10.2f} "
              f"{row['cpu_s_per_step'] / cpu:>6.2f} {row['completion_tokens_per_step']:>10.0f} "
              f"{row['prompt_tokens_per_step']:>11.0f} {row['load']:>5.1f}", flush=True)
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"rows": rows, "args": vars(args), "load_average": load}, f, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
