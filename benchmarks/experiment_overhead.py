"""What the experiment framework costs on top of planning.

1. A grid of greedy planners (no LLM): every object × both tasks × {greedy with the expert
   prior, greedy without a prior} × RUNS runs × every fault. Prints episodes per second and
   the share of wall time spent outside planning (1 − Σ planner_s / (wall × workers)), for
   a bare loop (run_episode only, no store), the in-process executor with the SQLite store
   (--workers 1) and the process pool (--workers 2).
2. A 100-participant grid: pomcp+hcm (16,384 simulations, as Basu et al.) from the expert model and each of
   the 100 crowd participants' models of the wall lamp, both tasks (every fault), 1 run: 404 episodes.
   Prints the framework's CPU time per episode (run_experiment's CPU minus the bare episodes', on
   greedy) as a share of pomcp+hcm's CPU time per episode, which should stay within 5 %.
   Needs Basu et al.'s files (../shared/basu2025 or $CAUSALPLAN_BASU2025_DIR); skipped without them.
3. The embedded LLM: llm+hcm on SmolLM2 (wall-lamp troubleshooting, every fault, response
   cache off so the model really runs). Model time is the record's llm_s (Σ of the steps' LLM latency_s); the
   framework's overhead is (wall − model time) / model time.

    .venv/bin/python benchmarks/experiment_overhead.py [--runs 5] [--skip-llm]

Timings on a shared machine are noisy; run it alone for figures worth quoting.
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import yaml

from causalplan.experiments import load_config, run_experiment
from causalplan.experiments.episode import play_spec
from causalplan.experiments.grid import expand
from causalplan.objects import CATALOGUE


def greedy_config(folder: Path, runs: int) -> Path:
    path = folder / "greedy.yaml"
    path.write_text(yaml.safe_dump({
        "name": "overhead-greedy",
        "objects": list(CATALOGUE),
        "tasks": ["assembly", "troubleshooting"],
        "planners": [{"name": "greedy", "label": "greedy+hcm"},
                     {"name": "greedy", "label": "greedy", "options": {"prior": "none"}}],
        "runs": runs,
        "seed": 1,
    }))
    return path


def bench_greedy(folder: Path, runs: int) -> None:
    exp = load_config(greedy_config(folder, runs))
    specs = expand(exp)
    n = len(specs)
    print(f"greedy grid: {n} episodes (7 objects × 2 tasks × 2 planners × {runs} runs × faults)")
    print(f"{'mode':34s} {'wall s':>8s} {'episodes/s':>11s} {'Σ planner s':>12s} {'outside planning':>17s}")

    t0 = time.perf_counter()
    planner_s = 0.0
    for spec in specs:  # the bare loop: same episodes, no store, no executor
        planner_s += play_spec(spec)["planner_s"]
    wall = time.perf_counter() - t0
    print(f"{'bare loop (play_spec, no store)':34s} {wall:8.2f} {n / wall:11.0f} {planner_s:12.3f} "
          f"{100 * (1 - planner_s / wall):16.1f}%")

    one = folder / "one.yaml"
    one.write_text(yaml.safe_dump({"name": "one", "objects": ["wall_lamp"], "tasks": ["assembly"],
                                   "planners": [{"name": "greedy"}], "runs": 2, "seed": 1}))
    t0 = time.perf_counter()
    run_experiment(load_config(one), folder / "one.sqlite", workers=2, progress=False)
    print(f"{'(process pool start-up: 2 episodes)':34s} {time.perf_counter() - t0:8.2f}")

    for workers in (1, 2):
        store = folder / f"greedy-{workers}.sqlite"
        t0 = time.perf_counter()
        s = run_experiment(exp, store, workers=workers, progress=False)
        wall = time.perf_counter() - t0
        assert s.played == n, f"{s.played} of {n} episodes played"
        busy = wall * workers
        print(f"{f'run_experiment --workers {workers} + SQLite':34s} {wall:8.2f} {n / wall:11.0f} {s.planner_s:12.3f} "
              f"{100 * (1 - s.planner_s / busy):16.1f}%")


#: POMCP simulations per step in the 100-participant grid (Basu et al.'s).
SIMULATIONS = 16384


def _crowd_config(folder: Path, planner: dict[str, Any], name: str) -> Path:
    path = folder / f"{name}.yaml"
    path.write_text(yaml.safe_dump({
        "name": name, "objects": ["wall_lamp"], "tasks": ["assembly", "troubleshooting"],
        "planners": [planner], "simulations": SIMULATIONS, "runs": 1, "seed": 1, "causal_model": ["expert", "crowd"],
    }))
    return path


def _bare_cpu(specs: list[Any]) -> float:
    """CPU seconds of the episodes alone (run_episode on the same problems, planners and seeds; no store, no executor)."""
    from causalplan.experiments.episode import _planner, _problem
    from causalplan.planners.run import run_episode

    t0 = time.process_time()
    for spec in specs:
        run_episode(_problem(spec.object_ref, spec.task, spec.fault, spec.hcm), _planner(spec), spec.seed)
    return time.process_time() - t0


def bench_crowd(folder: Path) -> None:
    """Framework CPU per episode (run_experiment's CPU minus the bare episodes', on a cheap planner, greedy) against
    pomcp+hcm's CPU per episode, on the same 404-episode grid. CPU time, not wall time: other work on the machine
    delays a process without making it do more, so the share holds on a loaded machine too."""
    from causalplan.errors import ConfigError

    t0 = time.perf_counter()
    try:
        cheap = load_config(_crowd_config(folder, {"name": "greedy"}, "overhead-crowd-greedy"))
        pomcp = load_config(_crowd_config(folder, {"name": "pomcp+hcm"}, "overhead-crowd"))
    except ConfigError as exc:
        print(f"\n100-participant grid: skipped ({exc})")
        return
    specs = expand(pomcp)
    n = len(specs)
    load_s = time.perf_counter() - t0
    print(f"\n100-participant grid: wall lamp, both tasks, every fault, expert + 100 crowd models, 1 run: {n} episodes "
          f"(loading both configs, 202 models resolved: {load_s:.2f} s, once)")
    _bare_cpu(expand(cheap)[:5])  # warm the caches (objects, planners) of this process
    rounds = []
    for r in range(3):  # the framework's CPU per episode: run_experiment on greedy, minus greedy's episodes
        c0 = time.process_time()
        s = run_experiment(cheap, folder / f"crowd-greedy-{r}.sqlite", workers=1, progress=False)
        run_cpu = time.process_time() - c0
        assert s.played == n
        rounds.append((run_cpu - _bare_cpu(expand(cheap))) / n)
    framework = min(rounds)
    _bare_cpu(specs[:2])  # numba compiled
    sample = specs[:: max(1, n // 101)]
    planner = _bare_cpu(sample) / len(sample)
    print(f"  framework CPU per episode (runner, leases, store, record): {1000 * framework:7.2f} ms "
          f"(best of 3 runs of the greedy grid, --workers 1; the rounds: {', '.join(f'{1000 * x:.2f}' for x in rounds)} ms)")
    print(f"  pomcp+hcm CPU per episode ({SIMULATIONS:,} simulations, {len(sample)} of the episodes): {1000 * planner:7.2f} ms")
    share = framework / planner
    print(f"  framework overhead: {100 * share:.1f} % of the planner's time per episode "
          f"({'within' if share <= 0.05 else 'OVER'} the 5 % budget)")
    t0 = time.perf_counter()
    s = run_experiment(pomcp, folder / "crowd-pomcp.sqlite", workers=2, progress=False)
    print(f"  (the pomcp+hcm grid itself, --workers 2: {s.played} episodes in {time.perf_counter() - t0:.1f} s wall)")


def bench_llm(folder: Path) -> None:
    if importlib.util.find_spec("causalplan.planners.hybrid") is None:
        print("llm+hcm: causalplan.planners.hybrid does not exist yet; skipped")
        return
    path = folder / "llm.yaml"
    path.write_text(yaml.safe_dump({
        "name": "overhead-llm",
        "objects": ["wall_lamp"],
        "tasks": ["troubleshooting"],
        "planners": [{"name": "llm+hcm", "options": {"llm": "smollm2", "cache": False}}],
        "runs": 1,
        "seed": 1,
    }))
    t0 = time.perf_counter()
    exp = load_config(path)  # builds the planner once: loads the model
    load_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    s = run_experiment(exp, folder / "llm.sqlite", workers=1, progress=False)
    wall = time.perf_counter() - t0
    model = s.llm_s
    print(f"\nllm+hcm on SmolLM2 (embedded), wall-lamp troubleshooting, {s.played} episodes, cache off, --workers 1")
    print(f"  config + model load          {load_s:8.2f} s (once per run, not counted below)")
    print(f"  wall (run_experiment)        {wall:8.2f} s")
    tokens = f"{s.prompt_tokens:,} prompt + {s.completion_tokens:,} completion tokens"
    print(f"  model time (Σ latency_s)     {model:8.2f} s   {tokens}")
    print(f"  planner outside the model    {s.planner_s - model:8.3f} s   (prompts, parsing, belief)")
    print(f"  episode loop outside planner {s.episode_s - s.planner_s:8.3f} s")
    print(f"  runner + store + executor    {wall - s.episode_s:8.3f} s")
    print(f"  framework overhead           {100 * (wall - model) / model:8.2f} % of model time")


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--runs", type=int, default=5, help="runs per cell of the greedy grid")
    ap.add_argument("--skip-llm", action="store_true")
    ap.add_argument("--only-crowd", action="store_true", help="only the 100-participant grid")
    args = ap.parse_args(argv)
    print(f"python {sys.version.split()[0]}, {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f}")
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        if not args.only_crowd:
            bench_greedy(folder, args.runs)
        bench_crowd(folder)
        if args.only_crowd:
            return
        if not args.skip_llm:
            os.environ.setdefault("CAUSALPLAN_CACHE_DIR", str(folder / "llm-cache"))
            bench_llm(folder)
    print(f"load average at the end {os.getloadavg()[0]:.2f} (2 cores; other work running inflates every figure)")


if __name__ == "__main__":
    main()
