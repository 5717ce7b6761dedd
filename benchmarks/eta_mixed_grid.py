"""How far off the progress ETA of `causalplan experiment run` is on a mixed grid.

A grid of greedy, random and oracle (under a millisecond an episode) and pomcp (SIMULATIONS
simulations a step: about a second an episode on a busy machine) on the wall lamp and flashlight,
both tasks, every fault, RUNS runs. After every
finished episode it records what two estimates say is left: the count-based rate (episodes left ×
wall time / episodes done: what rich's TimeRemainingColumn and the plain log line said before) and
:class:`causalplan.experiments.eta.EtaEstimate` (each planner's episodes weighted by its measured
episode time: what they say now, told the worker count as the runner tells it), and, from the same
records, the weighted estimate without the worker count (the parallelism only from the overlap seen:
what it said before). At the end the true time left of each point is known. Prints the mean absolute
error of each over the run, and each at about 40 % of the run (the issue's "5 s left at 26 s of 61 s").

    .venv/bin/python benchmarks/eta_mixed_grid.py [--runs 1] [--simulations 50000] [--workers 2]

Timings on a shared machine are noisy; the uptime load is printed beside the figures.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import yaml

from causalplan.experiments import load_config, run_experiment
from causalplan.experiments.eta import EtaEstimate


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=1)
    parser.add_argument("--simulations", type=int, default=50000)
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    folder = Path(tempfile.mkdtemp(prefix="eta-"))
    config = {
        "name": "eta", "objects": ["wall_lamp", "flashlight"], "tasks": ["assembly", "troubleshooting"],
        "runs": args.runs, "seed": 0,
        "planners": [{"name": "greedy"}, {"name": "random"}, {"name": "oracle"},
                     {"name": "pomcp", "options": {"simulations": args.simulations}}],
    }
    (folder / "eta.yaml").write_text(yaml.safe_dump(config), encoding="utf-8")
    exp = load_config(folder / "eta.yaml")
    from causalplan.experiments import expand

    planned = [s.planner_label for s in expand(exp)]
    eta = EtaEstimate(planned, workers=args.workers)
    overlap_only = EtaEstimate(planned)
    points: list[tuple[float, float | None, float]] = []  # (wall, weighted estimate, count-based estimate)
    before: list[float | None] = []  # the weighted estimate without the worker count
    started = time.perf_counter()

    def on_record(spec, record) -> None:  # type: ignore[no-untyped-def]
        wall = time.perf_counter() - started
        eta.played(spec.planner_label, float(record["elapsed_s"]), wall)
        overlap_only.played(spec.planner_label, float(record["elapsed_s"]), wall)
        before.append(overlap_only.seconds_left(wall))
        done = len(points) + 1
        points.append((wall, eta.seconds_left(wall), (len(planned) - done) * wall / done))

    run_experiment(exp, folder / "eta.sqlite", workers=args.workers, progress=False, on_record=on_record)
    total = time.perf_counter() - started
    known = [(t, w, c) for t, w, c in points if w is not None]  # the weighted estimate is unknown until each is measured
    errors_w = [abs(w - (total - t)) for t, w, _ in known]
    errors_c = [abs(c - (total - t)) for t, _, c in known]
    errors_b = [abs(b - (total - t)) for (t, w, _), b in zip(points, before, strict=True) if w is not None and b is not None]
    print(f"{len(points)} episodes ({', '.join(f'{planned.count(p)} {p}' for p in sorted(set(planned)))}), "
          f"{total:.1f} s, {args.workers} worker(s); load {os.getloadavg()[0]:.2f}")
    print(f"{len(known)} of {len(points)} points with a weighted estimate (the others: unknown, shown as ?); mean |error| "
          f"of the time left over them: weighted by planner {sum(errors_w) / len(errors_w):.1f} s, "
          f"count-based {sum(errors_c) / len(errors_c):.1f} s; weighted without the worker count "
          f"{sum(errors_b) / max(len(errors_b), 1):.1f} s")
    if os.environ.get("ETA_TRACE"):
        for t, w, c in points:
            print(f"  {t:6.1f} s: true {total - t:6.1f}  weighted {'?' if w is None else f'{w:6.1f}'}  count {c:6.1f}")
    at = min(points, key=lambda p: abs(p[0] - 0.4 * total))
    print(f"at {at[0]:.1f} s of {total:.1f} s ({total - at[0]:.1f} s left): weighted says "
          f"{'?' if at[1] is None else f'{at[1]:.1f}'} s, count-based says {at[2]:.1f} s")


if __name__ == "__main__":
    main()
