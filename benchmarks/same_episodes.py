"""Do two source trees play the same episodes? Plays one grid with each and compares them episode by episode.

Compared per episode (by key): planner, reward, Basu reward, steps, and the trajectory — every step's action,
observation, kind and reward, and an LLM step's raw answer, parsed action and β. Not compared: what is
allowed to change with the code (provenance, timing, planner settings, cache hits — a changed cache key
makes a rerun miss the cache, not answer differently).

    python benchmarks/same_episodes.py --base ../causalplan-old/src                  # a small grid: greedy, random,
        # oracle, POMCP and the LLM planners on a scripted backend (no model needed), 2 workers
    python benchmarks/same_episodes.py --base ../causalplan-old/src --preset quick   # the quick grid (embedded model)

``--base`` is the ``src`` folder of the other tree (e.g. ``git worktree add ../causalplan-old REV``); this
tree is the one this script lives in. ``--compare A.sqlite B.sqlite`` compares two stores already played (e.g.
``causalplan experiment run quick`` run from each tree with its own ``CAUSALPLAN_CACHE_DIR``). Prints the number
of episodes compared and the differences (exit 1 if any).
"""

from __future__ import annotations

import argparse
import json
import os
import sqlite3
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import yaml

HERE = Path(__file__).resolve().parents[1]
#: Scripted answers for every step (wall-lamp actions in turn; on the flashlight they name parts it lacks).
SCRIPT = [{"reasoning": "scripted", "next_step": {"action": verb, "parts": parts}} for verb, parts in (
    ("Replace", ["Lightbulb"]), ("Connect", ["Backplate", "Lamp_body"]), ("Replace", ["Cord"]),
    ("Inspect_and_correct_if_necessary", ["Lamp_body", "Lightbulb"]), ("Connect", ["Cord", "Lightbulb"]),
    ("Replace", ["Lamp_body"]), ("Connect", ["Lamp_body", "Lightbulb"]), ("Replace", ["Backplate"]),
)] * 8
STEP_KEYS = ("action", "observation", "kind", "reward", "basu_reward")
# `status` (the parser's old word) is gone from new records: `failure` is the one class, compared here
LLM_KEYS = ("raw", "parsed_action", "beta", "failure")


def small_grid(answers: Path) -> dict[str, Any]:
    scripted = {"llm": f"scripted:{answers}"}
    return {
        "name": "same", "objects": ["wall_lamp", "flashlight"], "tasks": ["assembly", "troubleshooting"],
        "planners": [{"name": "greedy"}, {"name": "greedy", "label": "greedy-none", "options": {"prior": "none"}},
                     {"name": "random"}, {"name": "oracle"}, {"name": "pomcp"}, {"name": "pomcp+hcm"},
                     {"name": "llm", "options": scripted}, {"name": "llm+hcm", "options": scripted}],
        "simulations": 256, "runs": 1, "faults": 2, "seed": 7,
    }


def play(src: Path, config: Path, store: Path, workers: int, cache_dir: Path) -> float:
    env = {**os.environ, "PYTHONPATH": str(src), "CAUSALPLAN_CACHE_DIR": str(cache_dir)}
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "causalplan", "experiment", "run", str(config), "--store", str(store),
                    "--workers", str(workers)], env=env, check=True, timeout=3600, stdout=subprocess.DEVNULL)
    return time.perf_counter() - t0


def _llm(info: dict[str, Any]) -> dict[str, Any] | None:
    call = info.get("llm") if isinstance(info, dict) else None
    return {k: call.get(k) for k in LLM_KEYS} if isinstance(call, dict) else None


def episodes(store: Path) -> dict[str, dict[str, Any]]:
    db = sqlite3.connect(store)
    db.row_factory = sqlite3.Row
    out = {}
    for row in db.execute("SELECT * FROM episodes"):
        r = dict(row)
        steps = json.loads(r["trajectory"]) if r.get("trajectory") else []
        out[r["episode_key"]] = {
            "planner": r["planner"], "reward": r["reward"], "basu_reward": r["basu_reward"], "steps": r["steps"],
            "trajectory": [{**{k: s.get(k) for k in STEP_KEYS}, "llm": _llm(s.get("info", {}))} for s in steps],
        }
    db.close()
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--base", type=Path, help="the src folder of the other tree")
    ap.add_argument("--compare", type=Path, nargs=2, metavar=("BASE", "THIS"), help="compare two stores, play nothing")
    ap.add_argument("--common", action="store_true", help="with --compare: only the episodes both stores hold (runs in progress)")
    ap.add_argument("--preset", help="a preset grid instead of the small one (e.g. quick)")
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    if args.compare:
        ea, eb = episodes(args.compare[0]), episodes(args.compare[1])
        if args.common:
            ea, eb = ({k: v for k, v in e.items() if k in ea and k in eb} for e in (ea, eb))
        return report(ea, eb, None)
    if args.base is None:
        ap.error("give --base SRC or --compare BASE THIS")
    with tempfile.TemporaryDirectory() as tmp:
        t = Path(tmp)
        if args.preset:
            config = t / "grid.yaml"
            raw = yaml.safe_load((HERE / "src/causalplan/experiments/presets" / f"{args.preset}.yaml").read_text())
            config.write_text(yaml.safe_dump(raw), encoding="utf-8")
        else:
            config = t / "grid.yaml"
            answers = t / "answers.json"
            answers.write_text(json.dumps([json.dumps(a) for a in SCRIPT]), encoding="utf-8")
            config.write_text(yaml.safe_dump(small_grid(answers), sort_keys=False), encoding="utf-8")
        a = play(args.base.resolve(), config, t / "base.sqlite", args.workers, t / "cache-base")
        b = play(HERE / "src", config, t / "this.sqlite", args.workers, t / "cache-this")
        return report(episodes(t / "base.sqlite"), episodes(t / "this.sqlite"), (a, b))


def report(ea: dict[str, dict[str, Any]], eb: dict[str, dict[str, Any]], times: tuple[float, float] | None) -> int:
    diffs = [k for k in sorted(set(ea) | set(eb)) if ea.get(k) != eb.get(k)]
    llm_steps = sum(1 for e in eb.values() for s in e["trajectory"] if s["llm"] is not None)
    print(f"episodes: base {len(ea)}, this tree {len(eb)}; LLM steps {llm_steps}; differing episodes: {len(diffs)}")
    if times is not None:
        print(f"wall time: base {times[0]:.0f} s, this tree {times[1]:.0f} s (load {os.getloadavg()[0]:.1f})")
    for k in diffs[:10]:
        print(f"  {k}:\n    base {ea.get(k)}\n    this {eb.get(k)}")
    return 1 if diffs else 0


if __name__ == "__main__":
    sys.exit(main())
