"""Do the weight layouts (backend option ``weights``) answer as the shipped file does? Greedy answers compared.

    .venv/bin/python benchmarks/llm_weights.py [--weights q8_0,q4_0] [--depths 0,2] [--objects wall_lamp,bicycle]
        [--threads 1] [--score]

A fixed set of prompts — every object (or ``--objects``), both tasks (troubleshooting its last fault), after
``--depths`` earlier steps (the problem's first attributes, each tried without success) — is asked through the
LLM planner's normal request path (``LLMPlanner("smollm2", temperature=0, cache=False, weights=…)``: the
planner's answer schema, constrained, greedy) once per layout. It prints, per layout, how many answers name the
same action as the shipped file's and how many are the same text, with the CPU seconds per answer (this
process, every thread; prompt evaluation included) and the load (``uptime``): on a shared 2-core machine the wall
time moves with the load, CPU seconds less so.

``--score`` also asks each prompt with ``policy: score`` (the log-likelihood of every untried action's answer
text, softmaxed over the candidates: p_LLM) and prints how far each layout's p_LLM is from the shipped file's
(total variation distance, the largest |Δ log p|, and whether the argmax is the same): how close to lossless a
conversion is, in the terms the planner uses.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections.abc import Iterator
from typing import Any

import numpy as np

from _machine import load_average  # benchmarks/ is the script's folder
from causalplan import assembly_problem, list_objects, load_object, troubleshooting_problem
from causalplan.llm.backends._weights import LAYOUTS
from causalplan.planners.llm import LLMPlanner
from causalplan.pomdp.problem import StepKind, StepOutcome


def problems(objects: list[str]) -> list[Any]:
    out = []
    for name in objects:
        obj = load_object(name)
        out += [assembly_problem(obj), troubleshooting_problem(obj, obj.faults[-1])]
    return out


def policies(layout: str, objects: list[str], depths: list[int], threads: int, **options: Any) -> Iterator[tuple[str, Any]]:
    """(prompt label, the planner's policy at that prompt) for each fixed prompt, for one layout."""
    planner = LLMPlanner("smollm2", temperature=0.0, cache=False, weights=layout, n_threads=threads, **options)
    for problem in problems(objects):
        for depth in depths:
            policy = planner.start(problem, np.random.default_rng(0))
            for attribute in list(problem.attributes)[:depth]:  # earlier steps, tried without success
                action = problem.action_for(attribute)
                policy.record(str(action), action, StepOutcome(False, StepKind.NEW, False, False, -1, -1))
            yield f"{problem.object.name}/{problem.task}/{depth}", policy


def answers(layout: str, objects: list[str], depths: list[int], threads: int) -> list[tuple[str, str, str]]:
    """(prompt label, action, text) of each fixed prompt, greedy, for one layout."""
    out = []
    for label, policy in policies(layout, objects, depths, threads):
        answer = policy.ask()
        out.append((label, str(answer.parsed.action), answer.response.text))
    return out


def scores(layout: str, objects: list[str], depths: list[int], threads: int) -> list[list[float]]:
    """p_LLM over the untried actions (``policy: score``) of each fixed prompt, for one layout."""
    return [policy.score()[2] for _, policy in policies(layout, objects, depths, threads, policy="score")]


def distance(p: list[float], q: list[float]) -> tuple[float, float, bool]:
    """Total variation distance, the largest |Δ log p|, and whether the argmax is the same."""
    tv = 0.5 * sum(abs(a - b) for a, b in zip(p, q, strict=True))
    dlog = max(abs(math.log(max(a, 1e-300)) - math.log(max(b, 1e-300))) for a, b in zip(p, q, strict=True))
    return tv, dlog, max(range(len(p)), key=p.__getitem__) == max(range(len(q)), key=q.__getitem__)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--weights", default="q8_0,q4_0", help="layouts compared with the shipped file, comma-separated")
    ap.add_argument("--depths", default="0,2", help="earlier steps in the prompts, comma-separated")
    ap.add_argument("--objects", default=",".join(list_objects()))
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--score", action="store_true", help="also compare p_LLM of policy: score")
    args = ap.parse_args(argv)
    layouts = [w.strip() for w in args.weights.split(",") if w.strip()]
    if any(w not in LAYOUTS for w in layouts):
        print(f"error: --weights {args.weights!r}: use a comma-separated list of {', '.join(LAYOUTS)}", file=sys.stderr)
        return 2
    objects = [o.strip() for o in args.objects.split(",") if o.strip()]
    depths = [int(d) for d in args.depths.split(",")]
    print(f"{len(objects) * 2 * len(depths)} prompts; uptime: {load_average()}")
    results: dict[str, list[tuple[str, str, str]]] = {}
    for layout in ["shipped", *[w for w in layouts if w != "shipped"]]:
        wall, cpu = time.perf_counter(), time.process_time()
        results[layout] = answers(layout, objects, depths, args.threads)
        wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
        n = len(results[layout])
        line = f"{layout}: {cpu / n:.2f} CPU-s per answer ({wall / n:.1f} s wall)"
        if layout != "shipped":
            base = results["shipped"]
            same = sum(a[1] == b[1] for a, b in zip(base, results[layout], strict=True))
            text = sum(a[2] == b[2] for a, b in zip(base, results[layout], strict=True))
            line += f"; same action as shipped {same}/{n} ({100 * same / n:.0f} %), same text {text}/{n}"
            for a, b in zip(base, results[layout], strict=True):
                if a[1] != b[1]:
                    line += f"\n    {a[0]}: shipped {a[1]}, {layout} {b[1]}"
        print(f"{line}; uptime: {load_average()}", flush=True)
    if args.score:
        base_p = scores("shipped", objects, depths, args.threads)
        for layout in [w for w in layouts if w != "shipped"]:
            d = [distance(p, q) for p, q in zip(base_p, scores(layout, objects, depths, args.threads), strict=True)]
            print(f"{layout}, policy score: p_LLM total variation from shipped mean {sum(x[0] for x in d) / len(d):.3f} "
                  f"(max {max(x[0] for x in d):.3f}), largest |Δ log p| {max(x[1] for x in d):.2f}, same argmax "
                  f"{sum(x[2] for x in d)}/{len(d)}; uptime: {load_average()}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
