"""How the planning-answer parser resolves part names: every catalogue part and alias in ~60 spellings
(spaces, hyphens, underscores, case, quotes, one letter short or long), written as JSON — to compare two
versions of the parser (written when the ``re.sub`` spelling of a name was removed as dead code).

    git worktree add ../causalplan-old REV                       # the other version, beside this checkout
    PYTHONPATH=../causalplan-old/src python benchmarks/part_spellings.py before.json
    PYTHONPATH=src python benchmarks/part_spellings.py after.json --compare before.json
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from causalplan import list_objects, load_object, troubleshooting_problem
from causalplan.llm import parsing


def spellings() -> dict[str, str | None]:
    out: dict[str, str | None] = {}
    for name in list_objects():
        obj = load_object(name)
        problem = troubleshooting_problem(obj, obj.faults[0].label)
        variants: set[str] = set()
        for n in set(obj.parts) | set(obj.aliases):
            for sep in (" ", "-", "_", "  ", " - ", ""):
                spelled = n.replace("_", sep)
                for v in (spelled, spelled.upper(), spelled.lower(), spelled.title()):
                    variants |= {v, f" {v} ", f"'{v}'"}
            variants |= {n[:-1], n + "s"}
        for v in sorted(variants):
            out[f"{name}|{v}"] = parsing._resolve_part(problem, v)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("out", type=Path)
    ap.add_argument("--compare", type=Path, default=None, help="an earlier output: print how many resolve otherwise")
    args = ap.parse_args()
    found = spellings()
    args.out.write_text(json.dumps(found, sort_keys=True), encoding="utf-8")
    print(f"{len(found)} spellings, {sum(v is not None for v in found.values())} resolve to a part")
    if args.compare:
        before = json.loads(args.compare.read_text(encoding="utf-8"))
        differ = [(k, before.get(k), v) for k, v in found.items() if before.get(k, "<absent>") != v]
        print(f"{len(differ)} of {len(found)} resolve otherwise than in {args.compare}")
        for k, old, new in differ[:20]:
            print(f"  {k!r}: {old!r} -> {new!r}")


if __name__ == "__main__":
    main()
