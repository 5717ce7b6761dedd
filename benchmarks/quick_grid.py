"""The quick grid with the default settings: wall time, CPU time, where the LLM's time goes, and run-to-run equality.

    .venv/bin/python benchmarks/quick_grid.py [--rounds 2] [--workers N] [--json FILE]

Each round runs ``causalplan experiment run quick`` exactly as a user would (the preset as shipped:
embedded SmolLM2, sequential decoding, jump-forward, no option changed) on a fresh store, a fresh
``$CAUSALPLAN_CACHE_DIR`` (response cache and kept prompt states) — so every LLM answer is decoded —
and prints:

- wall seconds and the CPU seconds of the run's processes (user + system of the finished children);
- the LLM's work from the store: steps, prompt tokens read (not served from the KV cache) and answer
  tokens, and the CPU they would take at the rates ``llm_kernels.py`` measures for one thread
  (``--prompt-rate``, ``--answer-rate``);
- the floor the CPU time sets: CPU seconds / cores, the wall time a perfect split over the cores gives;
- whether the rounds' episodes are identical (``same_episodes.py``'s comparison: rewards, every
  step's action and observation, each LLM answer's text).

The issue-21 target is ≤ 60 s wall on 2 cores; the floor line says whether the target can be met
by scheduling alone or needs less CPU. Print ``uptime`` beside it: other processes change every figure.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))

from _machine import load_average  # noqa: E402
from same_episodes import episodes, report  # noqa: E402


def llm_work(store: Path) -> dict[str, int]:
    """LLM steps, prompt tokens read and answer tokens of a quick-grid store."""
    import sqlite3

    out = {"steps": 0, "prompt_read": 0, "prompt": 0, "answer": 0}
    with sqlite3.connect(store) as db:
        for (traj,) in db.execute("SELECT trajectory FROM episodes"):
            stack: list[Any] = [json.loads(traj)]
            while stack:
                x = stack.pop()
                if isinstance(x, dict):
                    if "cached_prompt_tokens" in x and "prompt_tokens" in x:
                        out["steps"] += 1
                        out["prompt"] += int(x["prompt_tokens"])
                        out["prompt_read"] += int(x["prompt_tokens"]) - int(x["cached_prompt_tokens"])
                        out["answer"] += int(x.get("completion_tokens") or 0)
                    stack.extend(x.values())
                elif isinstance(x, list):
                    stack.extend(x)
    return out


def play(tmp: Path, workers: int | None) -> dict[str, Any]:
    env = dict(os.environ, CAUSALPLAN_CACHE_DIR=str(tmp / "cache"), PYTHONPATH=str(ROOT / "src"))
    env.pop("CAUSALPLAN_KV_STATES", None)  # the default place, inside the fresh cache folder
    store = tmp / "quick.sqlite"
    cmd = [sys.executable, "-m", "causalplan", "experiment", "run", "quick", "--store", str(store), "--no-progress"]
    if workers:
        cmd += ["--workers", str(workers)]
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, cwd=ROOT, timeout=3600)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if proc.returncode != 0:
        raise SystemExit(f"the quick grid failed ({proc.returncode}): {proc.stderr[-2000:]}")
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return {"wall_s": wall, "cpu_s": cpu, "store": store, **llm_work(store)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--workers", type=int, default=None, help="worker processes (default: the run's own, the CPU count)")
    ap.add_argument("--prompt-rate", type=float, default=125.0, help="prompt tokens per CPU-second at one thread")
    ap.add_argument("--answer-rate", type=float, default=55.0, help="answer tokens per CPU-second at one thread")
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    if args.rounds < 1:
        print("error: --rounds must be at least 1", file=sys.stderr)
        return 2
    cores = os.cpu_count() or 1
    print(f"the quick grid as shipped, {args.rounds} round(s) on fresh caches; uptime: {load_average()}", flush=True)
    rows = []
    with tempfile.TemporaryDirectory(prefix="causalplan-quick-") as tmp:
        for r in range(args.rounds):
            d = Path(tmp) / f"round{r}"
            d.mkdir()
            row = play(d, args.workers)
            rows.append(row)
            llm_cpu = row["prompt_read"] / args.prompt_rate + row["answer"] / args.answer_rate
            print(f"round {r + 1}: {row['wall_s']:.1f} s wall, {row['cpu_s']:.1f} CPU-s "
                  f"(floor on {cores} cores: {row['cpu_s'] / cores:.1f} s); LLM {row['steps']} steps, "
                  f"{row['prompt_read']:,} of {row['prompt']:,} prompt tokens read, {row['answer']:,} answer tokens "
                  f"≈ {row['prompt_read'] / args.prompt_rate:.0f} + {row['answer'] / args.answer_rate:.0f} = "
                  f"{llm_cpu:.0f} CPU-s at one thread; uptime: {load_average()}", flush=True)
        same = 0
        if len(rows) > 1:
            print("round 1 against each later round:")
            base = episodes(rows[0]["store"])
            for row in rows[1:]:
                same += report(base, episodes(row["store"]), None) == 0
        for row in rows:
            row["store"] = str(row["store"])
    best = min(row["wall_s"] for row in rows)
    print(f"fastest round {best:.1f} s (target ≤ 60 s); CPU floor {min(r['cpu_s'] for r in rows) / cores:.1f} s; "
          f"identical later rounds: {same}/{len(rows) - 1}")
    if args.json:
        Path(args.json).write_text(json.dumps({"rounds": rows, "args": vars(args), "uptime": load_average()}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
