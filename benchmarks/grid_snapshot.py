"""Play a small grid of every non-LLM planner and the scripted LLM planners, and write what the store
holds as JSON — to compare two versions of the code episode by episode (a refactoring must leave behaviour unchanged).

The grid: wall lamp, flashlight and desk lamp, both tasks, every fault, 3 runs; greedy (HCM and no prior),
random, oracle, pomcp and pomcp+hcm (256 simulations), llm and llm+hcm on ten scripted answers (valid,
repeated, unparseable, a part the object does not have, the wrong arity), and llm+hcm with
``selection: hcm`` over 3 samples, with the response cache on (its keys and requests are in the
snapshot: the prompts). Timing, provenance and LLM latency are left out (they differ run to run), and the package's
and the temporary folder's paths are written as ``<package>`` and ``<tmp>``.

    git worktree add ../causalplan-old REV                       # the other version, beside this checkout
    PYTHONPATH=src python benchmarks/grid_snapshot.py run --out after.json
    PYTHONPATH=../causalplan-old/src python benchmarks/grid_snapshot.py run --out before.json
    python benchmarks/grid_snapshot.py diff before.json after.json [--renamed]

``diff`` prints how many episodes and fields agree and the first differences. ``--renamed`` first maps
the words renamed in new records (an LLM call's ``status`` is gone, its ``failure`` kept; an
invalid action's reason ``unknown_part`` → ``hallucinated-part``, ``wrong_arity`` → ``wrong-arity``,
``wrong_verb`` → ``wrong-verb``, an empty answer's ``unparseable`` → ``empty``), so what is left is
every other difference.
"""

from __future__ import annotations

import argparse
import json
import re
import sqlite3
import sys
import tempfile
from pathlib import Path
from typing import Any

import yaml

ANSWERS = [
    {"reasoning": "r", "next_step": {"action": "Replace", "parts": ["Cord"]}},
    "no idea",
    {"reasoning": "r", "next_step": {"action": "Replace", "parts": ["Lightbulb"]}},
    {"reasoning": "r", "next_step": {"action": "Replace", "parts": ["Socket"]}},
    {"reasoning": "r", "next_step": {"action": "Inspect_and_correct_if_necessary", "parts": ["Lightbulb", "Cord"]}},
    {"reasoning": "r", "next_step": {"action": "Replace", "parts": ["Cord"]}},
    {"reasoning": "r", "next_step": {"action": "Replace", "parts": ["Lamp body", "Cord"]}},
    "I'm sorry, but I can't help with that.",
    {"reasoning": "r", "next_step": {"action": "Connect", "parts": ["Lamp_body", "Backplate"]}},
    {"reasoning": "r", "next_step": {"action": "Replace", "parts": ["Backplate"]}},
]


def _config(folder: Path) -> Path:
    script = folder / "answers.json"
    script.write_text(json.dumps([a if isinstance(a, str) else json.dumps(a) for a in ANSWERS * 6]), encoding="utf-8")
    llm = f"scripted:{script}"
    cached = {"cache": True, "cache_path": "cache.sqlite"}  # the response cache on: its keys cover every prompt
    raw = {
        "name": "snapshot",
        "objects": ["wall_lamp", "flashlight", "desk_lamp"],
        "tasks": ["assembly", "troubleshooting"],
        "planners": [
            {"name": "greedy", "label": "greedy+hcm"},
            {"name": "greedy", "label": "greedy", "options": {"prior": "none", "tie_break": "last"}},
            {"name": "random"},
            {"name": "oracle"},
            {"name": "pomcp", "options": {"simulations": 256}},
            {"name": "pomcp+hcm", "options": {"simulations": 256}},
            {"name": "llm", "options": {"llm": llm, **cached}},
            {"name": "llm+hcm", "options": {"llm": llm, **cached}},
            {"name": "llm+hcm", "label": "llm+hcm k3", "options": {"llm": llm, "samples": 3, "selection": "hcm", **cached}},
        ],
        "runs": 3,
        "seed": 18,
    }
    path = folder / "grid.yaml"
    path.write_text(yaml.safe_dump(raw, sort_keys=False), encoding="utf-8")
    return path


def run(out: Path, workers: int) -> None:
    import causalplan
    from causalplan.experiments import Store, comparable, load_config, run_experiment

    package = str(Path(causalplan.__file__).resolve().parent)  # catalogue objects' sources: the same files

    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        store = folder / "grid.sqlite"
        exp = load_config(_config(folder))
        summary = run_experiment(exp, store, workers=workers, progress=False)
        st = Store(store)
        try:
            rows = st.episodes("snapshot")
        finally:
            st.close()
        with sqlite3.connect(folder / "cache.sqlite") as db:
            cache = [list(r) for r in db.execute("SELECT key, request FROM responses ORDER BY key")]
        snapshot = {"episodes": [comparable(r) for r in rows],
                    "cache": cache}
        text = json.dumps(snapshot, sort_keys=True, indent=0).replace(str(folder), "<tmp>").replace(package, "<package>")
    out.write_text(text, encoding="utf-8")
    print(f"{summary.played} episodes played, {len(cache)} cached LLM requests, config hash {exp.config_hash}; wrote {out}")


_RENAMED = {"unknown_part": "hallucinated-part", "wrong_arity": "wrong-arity", "wrong_verb": "wrong-verb"}


def _renamed(value: Any) -> Any:
    """The renames applied to an older snapshot (see the module docstring)."""
    if isinstance(value, dict):
        out = {k: _renamed(v) for k, v in value.items() if k != "status" or "failure" not in value}
        if "failure" in value and value["failure"] == "empty":  # an empty answer's invalid action says so now
            for key in ("parsed_action",):
                if isinstance(out.get(key), str):
                    out[key] = out[key].replace("Invalid[unparseable]", "Invalid[empty]")
        return out
    if isinstance(value, list):
        return [_renamed(v) for v in value]
    if isinstance(value, str):
        return re.sub(r"Invalid\[(unknown_part|wrong_arity|wrong_verb)\]", lambda m: f"Invalid[{_RENAMED[m.group(1)]}]", value)
    return value


def _empty_actions(rows: list[dict[str, Any]]) -> None:
    """A step whose answer was empty: its action (and final action) is Invalid[empty] now."""
    for r in rows:
        for s in r.get("trajectory") or []:
            llm = (s.get("info") or {}).get("llm") or {}
            if llm.get("failure") == "empty":
                for holder, key in ((s, "action"), (s["info"], "final_action")):
                    if isinstance(holder.get(key), str):
                        holder[key] = holder[key].replace("Invalid[unparseable]", "Invalid[empty]")


def _differences(a: Any, b: Any, path: str, out: list[str]) -> None:
    if type(a) is not type(b):
        out.append(f"{path}: {a!r:.80} != {b!r:.80}")
    elif isinstance(a, dict):
        for k in sorted(set(a) | set(b)):
            if k not in a or k not in b:
                out.append(f"{path}.{k}: only in {'second' if k not in a else 'first'}")
            else:
                _differences(a[k], b[k], f"{path}.{k}", out)
    elif isinstance(a, list):
        if len(a) != len(b):
            out.append(f"{path}: {len(a)} items != {len(b)}")
        for i, (x, y) in enumerate(zip(a, b, strict=False)):
            _differences(x, y, f"{path}[{i}]", out)
    elif a != b:
        out.append(f"{path}: {a!r:.80} != {b!r:.80}")


def diff(first: Path, second: Path, renamed: bool) -> int:
    first_data, second_data = json.loads(first.read_text()), json.loads(second.read_text())
    a, b = first_data["episodes"], second_data["episodes"]
    if renamed:
        a = _renamed(a)
        _empty_actions(a)
    out: list[str] = []
    _differences(a, b, "", out)
    _differences(first_data["cache"], second_data["cache"], "cache", out)
    same_keys = [r["episode_key"] for r in a] == [r["episode_key"] for r in b]
    rewards = [(r["reward"], r["basu_reward"], r["steps"]) for r in a] == [(r["reward"], r["basu_reward"], r["steps"]) for r in b]
    same_cache = first_data["cache"] == second_data["cache"]
    print(f"{len(a)} / {len(b)} episodes; same keys in order: {same_keys}; same rewards and step counts: {rewards}; "
          f"same {len(first_data['cache'])} / {len(second_data['cache'])} LLM requests and cache keys: {same_cache}; "
          f"{len(out)} differing fields{' (after the issue-18 renames)' if renamed else ''}")
    for line in out[:20]:
        print("  " + line)
    return 0 if not out else 1


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="command", required=True)
    r = sub.add_parser("run")
    r.add_argument("--out", type=Path, required=True)
    r.add_argument("--workers", type=int, default=2)
    d = sub.add_parser("diff")
    d.add_argument("first", type=Path)
    d.add_argument("second", type=Path)
    d.add_argument("--renamed", action="store_true")
    args = ap.parse_args()
    if args.command == "run":
        run(args.out, args.workers)
    else:
        sys.exit(diff(args.first, args.second, args.renamed))


if __name__ == "__main__":
    main()
