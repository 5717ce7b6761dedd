"""Cost of one planning step of the embedded model: a 10-step bicycle assembly episode.

    .venv/bin/python benchmarks/llm_step.py [--steps 10] [--seed 0] [--threads N] [--free] [--no-jump-forward] [--json FILE]
    .venv/bin/python benchmarks/llm_step.py --compare [--steps 8] [--rounds 2]   # jump-forward against the other decodings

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

``--compare`` replays the same requests (bicycle assembly, step k's prompt after the first k actions
failed, constrained, temperature 0) through llama-cpp-python's ``create_chat_completion`` with its
default batch threads (every core: what the code ran before jump-forward), the same with
``n_threads_batch = n_threads``, check-first decoding (``jump_forward: false``) and jump-forward (the
default), in alternating rounds, each from a cleared KV cache
whose first request is not timed; it prints CPU and wall seconds per step, completion tokens and
forward passes, and the ratios, with ``uptime``.

The first step starts from an empty context (nothing served). Timings on a shared 2-core
machine are noisy: run it alone for figures worth quoting.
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
from causalplan.pomdp.reward import StepKind

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))  # _machine, beside this file
from _machine import load_average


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
    ap.add_argument("--no-jump-forward", action="store_true", help="the backend option jump_forward: false")
    ap.add_argument("--compare", action="store_true",
                    help="replay the same requests: the earlier decoding, create_chat_completion, check-first, jump-forward")
    ap.add_argument("--rounds", type=int, default=2, help="with --compare: rounds of each way, alternating")
    ap.add_argument("--model", default="smollm2", help="smollm2 or a path to a .gguf file")
    ap.add_argument("--json", default=None, help="also write the rows and summary to this file")
    ap.add_argument("--score-steps", type=int, default=3,
                    help="then steps of policy score on bicycle troubleshooting (66 + 12 candidates); 0: none")
    args = ap.parse_args(argv)

    import numpy as np

    if args.compare:
        return compare(args.model, args.steps, args.threads, args.rounds, args.json)
    planner = LLMPlanner(llm=args.model, cache=False, constrained=not args.free, n_threads=args.threads,
                         jump_forward=not args.no_jump_forward)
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
                "status": info["failure"],  # what parsing made of the answer (its class)
                "kind": str(outcome.kind),  # what the environment made of the action: new / repeat / invalid
                "action": str(decision.action),
                "observation": outcome.observation,
            }
        )
        r = rows[-1]
        print(
            f"{k:>4} {step_s:>7.2f} {r['prompt_tokens']:>6} {r['served_prefix']:>6} "
            f"{'' if perf_served is None else perf_served:>7} {r['completion_tokens']:>5}  {r['status']:<17} "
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



def compare(model: str, steps: int, threads: int | None, rounds: int, json_path: str | None) -> int:
    """Jump-forward against today's decoding on the same requests (see the module docstring)."""
    import llama_cpp

    from causalplan.llm.backends import embedded
    from causalplan.llm.backends.base import GenerationSettings, LLMRequest
    from causalplan.llm.parsing import answer_schema, parse_answer
    from causalplan.llm.prompts import HistoryEntry, build_messages

    class ChatCompletion(embedded.EmbeddedBackend):
        """The earlier decoding: llama-cpp-python's ``create_chat_completion`` (grammar over the whole vocabulary)."""

        def _generate_sequential(self, request):  # type: ignore[no-untyped-def]
            return self._generate_chat_completion(request)

    class MainThreads(ChatCompletion):
        """As before jump-forward: also the ``Llama`` loaded with llama-cpp-python's default batch threads (every core)."""

        def llama(self, logits_all: bool = False):  # type: ignore[no-untyped-def]
            return embedded.get_llama(self.path, self.n_ctx, self.n_threads, logits_all, n_threads_batch=os.cpu_count())

    path = None if model == "smollm2" else model
    ways = {
        "before jump-forward (batch threads = all cores)": MainThreads(path, n_threads=threads, jump_forward=False),
        "create_chat_completion, batch threads fixed": ChatCompletion(path, n_threads=threads, jump_forward=False),
        "check-first (jump_forward: false)": embedded.EmbeddedBackend(path, n_threads=threads, jump_forward=False),
        "jump-forward (the default)": embedded.EmbeddedBackend(path, n_threads=threads, jump_forward=True),
    }
    problem = assembly_problem(load_object("bicycle"))
    actions = [problem.action_for(a) for a in problem.attributes]
    schema = answer_schema(problem)
    requests = [
        LLMRequest(messages=build_messages(problem.object, problem.task, [HistoryEntry(str(a), False) for a in actions[:k]]),
                   settings=GenerationSettings(temperature=0.0, response_schema=schema, seed=k), step=k)
        for k in range(steps + 1)
    ]
    passes = [0]
    decode = llama_cpp.llama_decode

    def counted(ctx, batch):  # type: ignore[no-untyped-def]
        passes[0] += 1
        return decode(ctx, batch)

    llama_cpp.llama_decode = counted  # the jump-forward path's passes (llama-cpp-python's own calls bind their own)
    print(f"bicycle assembly, {steps} timed requests (+1 to fill the cache) × {rounds} rounds per way; uptime: {load_average()}")
    stats: dict[str, dict[str, list[float]]] = {w: {"cpu": [], "wall": [], "tokens": [], "passes": [], "ok": []} for w in ways}
    for r in range(rounds):
        for name, backend in ways.items():
            llama = backend.llama()
            llama.reset()
            llama_cpp.llama_memory_clear(llama_cpp.llama_get_memory(llama._ctx.ctx), True)
            backend.generate(requests[0])
            for req in requests[1:]:
                passes[0] = 0
                cpu, wall = time.process_time(), time.perf_counter()
                resp = backend.generate(req)
                st = stats[name]
                st["cpu"].append(time.process_time() - cpu)
                st["wall"].append(time.perf_counter() - wall)
                st["tokens"].append(resp.completion_tokens)
                st["passes"].append(passes[0])
                st["ok"].append(parse_answer(resp.text, problem).failure in ("ok-new", "repeat"))
            s = stats[name]
            print(f"  round {r + 1} {name}: {statistics.fmean(s['cpu'][-steps:]):.2f} CPU-s/step", flush=True)
    llama_cpp.llama_decode = decode
    summary = {}
    names = list(ways)
    print(f"\n{'way':<52} {'CPU-s/step':>10} {'s/step':>7} {'tokens':>6} {'passes':>6}  valid")
    for name, s in stats.items():
        summary[name] = {k: statistics.fmean(v) for k, v in s.items()}
        m = summary[name]
        shown_passes = f"{m['passes']:.0f}" if name in names[2:] else "-"
        print(f"{name:<52} {m['cpu']:>10.2f} {m['wall']:>7.2f} {m['tokens']:>6.1f} {shown_passes:>6}  "
              f"{sum(s['ok'])}/{len(s['ok'])}")
    main, fixed, check, jump = (summary[n]["cpu"] for n in names)
    print(f"CPU time per step: jump-forward {main / jump:.2f}× lower than the decoding before jump-forward (target ≥ 1.5×), "
          f"{fixed / jump:.2f}× lower than create_chat_completion with the thread fix, {check / jump:.2f}× lower than "
          f"check-first; check-first {fixed / check:.2f}× lower than create_chat_completion")
    print(f"uptime at the end: {load_average()}")
    if json_path:
        with open(json_path, "w") as f:
            json.dump({"summary": summary, "stats": stats, "uptime": load_average()}, f, indent=2)
    return 0


def score_cost(model: str, steps: int, seed: int, threads: int | None) -> dict:
    """The cost of ``policy: score`` — the log-likelihood of every untried action's answer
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
