"""Cost of k answers per step (option ``samples``, issue 11 §2) on the embedded model.

    .venv/bin/python benchmarks/sampling_cost.py [--steps 4] [--ks 1,2,4,8] [--object wall_lamp] [--sequential] [--json FILE]

Plays the ``llm`` planner (SmolLM2-135M-Instruct, schema-constrained answers, temperature 0.7, no
response cache) for ``--steps`` steps of the object's assembly at each k and prints seconds per
step and the ratio to k = 1. The k answers of a step are decoded together as batched sequences
of one llama.cpp context that share the prompt's KV cells (``batch: true``, the engine of
``llm/backends/_batch.py``, ``parallel`` = the largest k); ``--sequential`` measures the
fallback instead (k calls one after the other, ``batch: false``). Each k plays the same seed,
so the prompts match; one untimed warm-up step (another seed) loads the model and makes the engine
first. Timings on a shared 2-core machine are noisy: run it alone for figures worth quoting.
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


def play(k: int, steps: int, obj: str, seed: int, batch: bool, parallel: int) -> dict:
    import numpy as np

    opts = {"batch": True, "parallel": parallel} if batch else {}
    planner = LLMPlanner(llm="smollm2", cache=False, samples=k, selection="first", temperature=0.7, **opts)
    problem = assembly_problem(load_object(obj))
    env = Environment(problem)
    policy = planner.start(problem, np.random.default_rng(seed))
    seconds, completion, prompt = [], 0, 0
    for _ in range(steps):
        if env.done:
            break
        t = time.perf_counter()
        decision = policy.decide([])
        seconds.append(time.perf_counter() - t)
        calls = llm_calls(decision.info)
        completion += sum(c.completion_tokens for c in calls)
        prompt += sum(c.prompt_tokens for c in calls)
        outcome = env.step(decision.action)
        policy.observe(decision, outcome)
    return {"k": k, "steps": len(seconds), "s_per_step": statistics.fmean(seconds), "seconds": seconds,
            "completion_tokens_per_step": completion / len(seconds), "prompt_tokens_per_step": prompt / len(seconds)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--steps", type=int, default=4)
    ap.add_argument("--ks", default="1,2,4,8")
    ap.add_argument("--object", default="wall_lamp")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--sequential", action="store_true", help="the fallback: k calls in turn (batch: false)")
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    ks = [int(k) for k in args.ks.split(",")]
    load = os.getloadavg()[0]
    print(f"embedded SmolLM2-135M, {args.object} assembly, {args.steps} steps per k, "
          f"{'sequential fallback' if args.sequential else 'batched sequences'}; load average {load:.2f}")
    print(f"{'k':>3} {'s/step':>8} {'× k=1':>6} {'compl/step':>10} {'prompt/step':>11}")
    rows = []
    t0 = time.perf_counter()
    for k in sorted({1, max(ks)}):  # warm-up: load the model, make the engines (streams for k = 1, unified for a group)
        play(k, 1, args.object, args.seed + 1, not args.sequential, max(ks))
    print(f"warm-up (model load, engine, one step): {time.perf_counter() - t0:.1f} s")
    for k in ks:
        row = play(k, args.steps, args.object, args.seed, not args.sequential, max(ks))
        rows.append(row)
        base = rows[0]["s_per_step"]
        print(f"{k:>3} {row['s_per_step']:>8.2f} {row['s_per_step'] / base:>6.2f} "
              f"{row['completion_tokens_per_step']:>10.0f} {row['prompt_tokens_per_step']:>11.0f}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"rows": rows, "args": vars(args), "load_average": load}, f, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
