"""Throughput of LLM planning on the embedded model: many episodes through one model at once.

    .venv/bin/python benchmarks/llm_throughput.py [--episodes 1,2,4,8,16] [--sequential 1,8] [--steps 6]
        [--reasoning full] [--threads N] [--parallel P] [--grid] [--grid-sequential] [--json FILE]

Plays N episodes of the ``llm`` planner at once (wall lamp and flashlight, assembly and
troubleshooting, SmolLM2-135M-Instruct, JSON-schema-constrained answers, temperature 0.7, no
response cache), each for ``--steps`` steps (or until it ends), and prints per N:

- **useful steps/s**: steps whose answer was a valid action not taken before (class ``ok-new``) —
  repeats and invalid answers cost a step but do not plan;
- steps/s, completion tokens/s (answer tokens decoded) and prompt tokens/s (prompt tokens
  read, i.e. not served from the KV cache), and the mean seconds a step waited for its answer;
- the load average (``os.getloadavg``) over the run, since other processes on the machine
  change every figure.

``batched``: the episodes run in threads and feed one :class:`BatchEngine` (``batch=true``:
one llama.cpp context, ``parallel`` sequences, a fresh engine for each N). ``sequential``: today's
path (``batch=false``), the episodes one after another — what one worker process of the local
executor does; more concurrent episodes do not make it faster (they would wait for the model's lock).

``--grid`` also times ``causalplan experiment run`` of the ``quick`` preset with ``batch: true`` on the
LLM planners, on a fresh store and a fresh ``$CAUSALPLAN_CACHE_DIR``, and ``--grid-sequential`` the
same grid with ``batch: false`` (the preset as shipped), printing the wall time and the mean reward of
each planner.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from causalplan import assembly_problem, load_object, troubleshooting_problem
from causalplan.llm.backends import embedded
from causalplan.planners.llm import LLMPlanner
from causalplan.pomdp.problem import Environment

ROOT = Path(__file__).resolve().parents[1]


def load() -> str:
    one, five, _ = os.getloadavg()
    return f"load {one:.2f}/{five:.2f}"


def problems(n: int) -> list[Any]:
    """N problems cycling over wall lamp / flashlight × assembly / troubleshooting (faults in turn)."""
    out = []
    objects = [load_object("wall_lamp"), load_object("flashlight")]
    for i in range(n):
        obj = objects[i % 2]
        if (i // 2) % 2 == 0:
            out.append(assembly_problem(obj))
        else:
            out.append(troubleshooting_problem(obj, fault=obj.faults[(i // 4) % len(obj.faults)]))
    return out


def play(planner: LLMPlanner, problem: Any, seed: int, steps: int, rows: list[dict[str, Any]]) -> None:
    env = Environment(problem)
    policy = planner.start(problem, np.random.default_rng(seed))
    for _ in range(steps):
        if env.done:
            break
        t = time.perf_counter()
        decision = policy.decide([])
        wait = time.perf_counter() - t
        outcome = env.step(decision.action)
        policy.observe(decision, outcome)
        call = decision.info.llm
        rows.append(
            {
                "status": str(call.failure),
                "prompt_tokens": call.prompt_tokens,
                "cached_prompt_tokens": call.cached_prompt_tokens or 0,
                "completion_tokens": call.completion_tokens,
                "wait_s": wait,
            }
        )


def run(n: int, batch: bool, args: argparse.Namespace) -> dict[str, Any]:
    options: dict[str, Any] = {"cache": False, "temperature": 0.7, "reasoning": args.reasoning, "batch": batch}
    if args.threads:
        options["n_threads"] = args.threads
    if batch and args.parallel:
        options["parallel"] = args.parallel
    planner = LLMPlanner(llm=args.model, **options)
    raw = planner.backend
    while hasattr(raw, "inner"):
        raw = raw.inner
    if batch:
        raw.engine()  # type: ignore[attr-defined]  # load before timing
    else:
        raw.llama()  # type: ignore[attr-defined]
    rows: list[dict[str, Any]] = []
    before = os.getloadavg()[0]
    t0 = time.perf_counter()
    if batch:
        threads = [
            threading.Thread(target=play, args=(planner, p, args.seed + i, args.steps, rows)) for i, p in enumerate(problems(n))
        ]
        for th in threads:
            th.start()
        for th in threads:
            th.join()
    else:
        for i, p in enumerate(problems(n)):
            play(planner, p, args.seed + i, args.steps, rows)
    wall = time.perf_counter() - t0
    stats = raw.engine().stats() if batch else {}  # type: ignore[attr-defined]
    if batch:
        embedded.close_engines()
    evaluated = sum(r["prompt_tokens"] - r["cached_prompt_tokens"] for r in rows)
    return {
        "mode": "batched" if batch else "sequential",
        "episodes": n,
        "threads": raw.n_threads,  # type: ignore[attr-defined]
        "parallel": raw.parallel if batch else 1,  # type: ignore[attr-defined]
        "steps": len(rows),
        "useful_steps": sum(r["status"] == "ok-new" for r in rows),
        "wall_s": wall,
        "steps_per_s": len(rows) / wall,
        "useful_steps_per_s": sum(r["status"] == "ok-new" for r in rows) / wall,
        "completion_tokens_per_s": sum(r["completion_tokens"] for r in rows) / wall,
        "prompt_tokens_per_s": evaluated / wall,
        "mean_completion_tokens": statistics.fmean(r["completion_tokens"] for r in rows),
        "mean_wait_s": statistics.fmean(r["wait_s"] for r in rows),
        "load_before": before,
        "load_after": os.getloadavg()[0],
        "engine": stats,
    }


def grid(batch: bool) -> dict[str, Any]:
    """``causalplan experiment run quick`` (batched as the preset says, or with batch: false) on fresh dirs."""
    import yaml

    from causalplan.experiments.store import Store

    with tempfile.TemporaryDirectory(prefix="causalplan-quick-") as tmp:
        preset = yaml.safe_load((ROOT / "src/causalplan/experiments/presets/quick.yaml").read_text())
        for p in preset["planners"]:
            if p["name"].startswith("llm"):
                p.setdefault("options", {})["batch"] = batch
        preset["name"] = "quick-batched" if batch else "quick-sequential"
        config = str(Path(tmp) / f"{preset['name']}.yaml")
        Path(config).write_text(yaml.safe_dump(preset))
        env = dict(os.environ, CAUSALPLAN_CACHE_DIR=str(Path(tmp) / "cache"))
        store = Path(tmp) / "quick.sqlite"
        before = os.getloadavg()[0]
        t0 = time.perf_counter()
        cmd = [sys.executable, "-m", "causalplan", "experiment", "run", config, "--store", str(store), "--no-progress"]
        proc = subprocess.run(cmd, env=env, capture_output=True, text=True, cwd=ROOT)
        wall = time.perf_counter() - t0
        if proc.returncode != 0:
            raise SystemExit(f"the quick grid failed: {proc.stderr[-2000:]}")
        with Store(store) as st:
            records = st.records(with_trajectory=False)
        by: dict[str, list[float]] = {}
        for r in records:
            by.setdefault(str(r.planner_label or r.planner), []).append(r.reward_pct)
        return {
            "mode": "batched" if batch else "sequential",
            "wall_s": wall,
            "episodes": len(records),
            "mean_reward_pct": {k: statistics.fmean(v) for k, v in sorted(by.items())},
            "load_before": before,
            "load_after": os.getloadavg()[0],
        }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--episodes", default="1,2,4,8,16", help="concurrent episodes, batched path")
    ap.add_argument("--sequential", default="1,8", help="episodes, sequential path ('' to skip)")
    ap.add_argument("--steps", type=int, default=6, help="steps per episode")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--reasoning", default="full", choices=["full", "short", "none"])
    ap.add_argument("--threads", type=int, default=None, help="llama.cpp threads (default: the backend's)")
    ap.add_argument("--parallel", type=int, default=None, help="batched sequences (default: the backend's)")
    ap.add_argument("--model", default="smollm2")
    ap.add_argument("--grid", action="store_true", help="also time the quick grid with batch: true")
    ap.add_argument("--grid-sequential", action="store_true", help="also time the quick grid with batch: false")
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)

    results: list[dict[str, Any]] = []
    print(f"{os.cpu_count()} cores; {load()}; reasoning {args.reasoning}; {args.steps} steps per episode")
    print(f"{'mode':<10} {'N':>3} {'thr×par':>7} {'steps':>5} {'useful/s':>8} {'steps/s':>7} {'compl tok/s':>11} "
          f"{'prompt tok/s':>12} {'s/step wait':>11}  load")
    plan = [(n, False) for n in map(int, filter(None, args.sequential.split(",")))]
    plan += [(n, True) for n in map(int, filter(None, args.episodes.split(",")))]
    for n, batch in plan:
        r = run(n, batch, args)
        results.append(r)
        print(f"{r['mode']:<10} {n:>3} {r['threads']:>3}×{r['parallel']:<3} {r['steps']:>5} {r['useful_steps_per_s']:>8.2f} "
              f"{r['steps_per_s']:>7.2f} {r['completion_tokens_per_s']:>11.1f} {r['prompt_tokens_per_s']:>12.1f} "
              f"{r['mean_wait_s']:>11.2f}  {r['load_before']:.2f}→{r['load_after']:.2f}", flush=True)
    seq = [r for r in results if r["mode"] == "sequential"]
    if seq:
        base = statistics.fmean(r["steps_per_s"] for r in seq)
        for r in results:
            if r["mode"] == "batched":
                print(f"batched N={r['episodes']}: {r['steps_per_s'] / base:.1f}× the sequential steps/s ({base:.2f})")
    grids = []
    for batch, wanted in ((True, args.grid), (False, args.grid_sequential)):
        if wanted:
            g = grid(batch)
            grids.append(g)
            rewards = ", ".join(f"{k} {v:.0f} %" for k, v in g["mean_reward_pct"].items())
            print(f"quick grid ({g['mode']}): {g['wall_s']:.0f} s for {g['episodes']} episodes, "
                  f"load {g['load_before']:.2f}→{g['load_after']:.2f}; mean reward {rewards}", flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps({"rows": results, "grids": grids, "args": vars(args)}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
