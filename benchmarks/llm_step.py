"""Cost of one planning step of the embedded model: a 10-step bicycle assembly episode.

    .venv/bin/python benchmarks/llm_step.py [--steps 10] [--seed 0] [--threads N] [--free] [--json FILE]

Plays the ``llm`` planner (SmolLM2-135M-Instruct through llama-cpp-python, schema-constrained
answers unless ``--free``, no response cache) for 10 steps of bicycle assembly and prints,
per step and on average: seconds per planning step, prompt and completion tokens, and the
share of prompt tokens served from the KV cache.

How the KV-cache share is measured (two independent ways, both printed):
1. *prefix*: the backend compares the tokens held in the llama.cpp context before the call
   (``Llama._input_ids[:n_tokens]``) with the new prompt's tokens (the first
   ``usage.prompt_tokens`` of ``_input_ids`` after the call); their longest common prefix is
   what ``Llama.generate`` keeps (one token less if the whole prompt matched).
   This is ``LLMResponse.cached_prompt_tokens``.
2. *perf counter*: llama.cpp's ``llama_perf_context(ctx).n_p_eval`` (prompt tokens actually
   decoded in batches) before and after the call; served = prompt_tokens − Δn_p_eval.
   (It can read one token high: a prompt tail of a single token is decoded as a generation
   step, counted in ``n_eval`` — hence "1" on the first step.)

The first step starts from an empty context (nothing served). Timings on a shared 2-core
machine are noisy: run it alone for figures worth quoting.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time

from causalplan import assembly_problem, load_object
from causalplan.planners.llm import LLMPlanner
from causalplan.planners.record import llm_calls
from causalplan.pomdp.problem import Environment
from causalplan.pomdp.reward import StepKind


def n_p_eval(llama) -> int | None:
    try:
        import llama_cpp

        return int(llama_cpp.llama_perf_context(llama._ctx.ctx).n_p_eval)
    except Exception:
        return None


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--steps", type=int, default=10)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=None, help="llama.cpp threads (default: half the cores)")
    ap.add_argument("--free", action="store_true", help="free answers (no JSON-schema constraint)")
    ap.add_argument("--model", default="smollm2", help="smollm2 or a path to a .gguf file")
    ap.add_argument("--json", default=None, help="also write the rows and summary to this file")
    ap.add_argument("--score-steps", type=int, default=3,
                    help="then steps of policy score on bicycle troubleshooting (66 + 12 candidates); 0: none")
    args = ap.parse_args(argv)

    import numpy as np

    planner = LLMPlanner(llm=args.model, cache=False, constrained=not args.free, n_threads=args.threads)
    backend = planner.backend
    while hasattr(backend, "inner"):
        backend = backend.inner
    t0 = time.perf_counter()
    llama = backend.llama()  # type: ignore[attr-defined]
    load_s = time.perf_counter() - t0
    problem = assembly_problem(load_object("bicycle"))
    env = Environment(problem)
    policy = planner.start(problem, np.random.default_rng(args.seed))
    rows = []
    print(
        f"model {backend.model}, threads {backend.n_threads}, constrained {planner.constrained}, "  # type: ignore[attr-defined]
        f"load {load_s:.2f} s"
    )
    print(f"{'step':>4} {'s/step':>7} {'prompt':>6} {'served':>6} {'served*':>7} {'compl':>5}  status  action")
    for k in range(1, args.steps + 1):
        if env.done:
            break
        before = n_p_eval(llama)
        t = time.perf_counter()
        decision = policy.decide([])
        step_s = time.perf_counter() - t
        after = n_p_eval(llama)
        outcome = env.step(decision.action)
        policy.observe(decision, outcome)
        info = llm_calls(decision.info)[0].model_dump()
        perf_served = info["prompt_tokens"] - (after - before) if before is not None and after is not None else None
        rows.append(
            {
                "step": k,
                "seconds": step_s,
                "prompt_tokens": info["prompt_tokens"],
                "served_prefix": info["cached_prompt_tokens"],
                "served_perf": perf_served,
                "completion_tokens": info["completion_tokens"],
                "status": info["status"],  # what parsing made of the answer
                "kind": str(outcome.kind),  # what the environment made of the action: new / repeat / invalid
                "action": str(decision.action),
                "observation": outcome.observation,
            }
        )
        r = rows[-1]
        print(
            f"{k:>4} {step_s:>7.2f} {r['prompt_tokens']:>6} {r['served_prefix']:>6} "
            f"{'' if perf_served is None else perf_served:>7} {r['completion_tokens']:>5}  {r['status']:<7} "
            f"{r['action']} {'Success' if outcome.observation else 'Failure'}"
        )
    prompt = sum(r["prompt_tokens"] for r in rows)
    summary = {
        "steps": len(rows),
        "mean_s_per_step": statistics.fmean(r["seconds"] for r in rows),
        "median_s_per_step": statistics.median(r["seconds"] for r in rows),
        "mean_prompt_tokens": prompt / len(rows),
        "mean_completion_tokens": statistics.fmean(r["completion_tokens"] for r in rows),
        "kv_served_share_prefix": sum(r["served_prefix"] for r in rows) / prompt,
        "kv_served_share_after_first": (
            sum(r["served_prefix"] for r in rows[1:]) / max(1, sum(r["prompt_tokens"] for r in rows[1:]))
        ),
        "kv_served_share_perf": (
            sum(r["served_perf"] for r in rows) / prompt if all(r["served_perf"] is not None for r in rows) else None
        ),
        # a repeat is a valid action but a wasted step: counted apart from the new ones
        "new_actions": sum(r["kind"] == StepKind.NEW for r in rows),
        "repeats": sum(r["kind"] == StepKind.REPEAT for r in rows),
        "invalid_answers": sum(r["kind"] == StepKind.INVALID for r in rows),
        "load_s": load_s,
    }
    print(
        f"\nmean {summary['mean_s_per_step']:.2f} s/step (median {summary['median_s_per_step']:.2f}); "
        f"prompt {summary['mean_prompt_tokens']:.0f} tokens/step, completion {summary['mean_completion_tokens']:.0f}; "
        f"KV cache served {100 * summary['kv_served_share_prefix']:.1f}% of prompt tokens "
        f"({100 * summary['kv_served_share_after_first']:.1f}% after step 1"
        + (f"; perf counter {100 * summary['kv_served_share_perf']:.1f}%" if summary["kv_served_share_perf"] is not None else "")
        + f"); {summary['new_actions']}/{len(rows)} answers were new valid actions, "
        f"{summary['repeats']} repeats, {summary['invalid_answers']} invalid"
    )
    if args.score_steps:
        summary["score"] = score_cost(args.model, args.score_steps, args.seed, args.threads)
        s = summary["score"]
        print(f"policy score (bicycle troubleshooting, {s['candidates']} candidates): {s['mean_s_per_step']:.2f} s/step, "
              f"{s['evaluated_tokens_per_step']:.0f} tokens decoded per step — sampling above: "
              f"{summary['mean_s_per_step']:.2f} s/step")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"rows": rows, "summary": summary, "args": vars(args)}, f, indent=2)
    return 0


def score_cost(model: str, steps: int, seed: int, threads: int | None) -> dict:
    """Issue 11 §3: the cost of ``policy: score`` — the log-likelihood of every untried action's answer
    text (bicycle troubleshooting: 66 inspections + 12 replacements) — per step, beside sampling."""
    import numpy as np

    from causalplan import troubleshooting_problem

    obj = load_object("bicycle")
    problem = troubleshooting_problem(obj, obj.faults[-1])
    planner = LLMPlanner(llm=model, cache=False, policy="score", n_threads=threads)
    env = Environment(problem)
    policy = planner.start(problem, np.random.default_rng(seed))
    seconds, evaluated, candidates = [], [], len(problem.attributes)
    for k in range(1, steps + 1):
        if env.done:
            break
        t = time.perf_counter()
        decision = policy.decide([])
        seconds.append(time.perf_counter() - t)
        call = llm_calls(decision.info)[0]
        evaluated.append(call.completion_tokens + call.prompt_tokens - (call.cached_prompt_tokens or 0))
        print(f"score step {k}: {seconds[-1]:.2f} s, {len(decision.info.distribution)} candidates, "  # type: ignore[union-attr]
              f"{evaluated[-1]} tokens decoded, {decision.action}")
        policy.observe(decision, env.step(decision.action))
    return {"steps": len(seconds), "candidates": candidates, "mean_s_per_step": statistics.fmean(seconds),
            "evaluated_tokens_per_step": statistics.fmean(evaluated)}


if __name__ == "__main__":
    sys.exit(main())
