"""A store of a million episodes: written in bulk (generated rows, not played), then timed as a user meets it.

- The experiment: planner ``random`` on the wall lamp's assembly task, ``--episodes`` runs (default 1,000,000,
  the largest grid a config may have). Its first ``--templates`` episodes (default 256) are played for real; every
  other stored row is a copy of one of them (the template of the same position modulo their number) under the
  episode's own key, run index, seed and episode index, so the rows are valid records with a spread of rewards.
  The last ``--leave`` episodes of the grid (default 64) are not stored: a resumed run plays them.
- Written with one multi-row INSERT per ``--batch`` rows (default 5,000), straight into the episodes table, times
  spread over the 24 hours before now (so that ``status`` finds a few thousand in its rate window).
- Printed: the config file's path (``causalplan experiment run CONFIG --store URL`` resumes the grid), and, unless
  ``--no-measure``, the wall time and peak memory (RSS) of ``causalplan status``, of the resumed run (with its
  time to skip the stored episodes, up to the first new episode), and of ``causalplan report``, each a process of
  its own; the report's peak RSS must stay under ``--report-rss-mib`` (default 512 MiB: it streams the rows, holding
  their sums and no row), else the run fails (exit status 1).

    .venv/bin/python benchmarks/million.py [--episodes N] [--store URL] [--dir DIR] [--leave K] [--no-measure]

Without ``--store`` the store is ``DIR/million.sqlite`` (``--dir``, default ``./million-store``). Targets: status
< 2 s, the resumed run's skip < 10 s, the report < 60 s, memory bounded. The load (``uptime``) is printed beside.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from collections.abc import Iterator, Sequence
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import Any

import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).resolve().parent))  # _machine, beside this file
from _machine import uptime  # noqa: E402

#: The report's peak RSS (MiB) above which ``--measure`` fails: the interpreter, numpy and matplotlib take ~120 MiB,
#: the streamed pass a few more; a report that held every row of a million would need ~3,000 MiB.
REPORT_RSS_MIB = 512
#: KiB a stored episode row (without its steps) takes as a Python dict, as the report read them before it streamed
#: (3,014 MiB peak at 1,000,000 rows).
ROW_KIB = 3

#: What a resumed run prints when it is about to play its first new episode (the probe below).
FIRST_EPISODE = "first-new-episode-at"


#: ``--paired``: two planners whose episodes the report pairs (its headline comparison), half the grid each.
PAIRED = [{"name": "greedy", "label": "greedy+hcm"}, {"name": "greedy", "label": "greedy", "options": {"prior": "none"}}]


def planners(paired: bool) -> list[dict[str, Any]]:
    return PAIRED if paired else [{"name": "random"}]


def write_config(folder: Path, episodes: int, name: str = "million", paired: bool = False) -> Path:
    path = folder / f"{name}.yaml"
    config = {"name": name, "objects": ["wall_lamp"], "tasks": ["assembly"], "planners": planners(paired),
              "runs": episodes // len(planners(paired)), "seed": 1}
    if paired:
        config["comparisons"] = [["greedy+hcm", "greedy"]]
    path.write_text(yaml.safe_dump(config))
    return path


def generated_rows(config: Path, stored: int, templates: int) -> Iterator[dict[str, Any]]:
    """The store rows of the grid's first ``stored`` episodes: ``templates`` played, the rest copies of them."""
    from causalplan.experiments import load_config
    from causalplan.experiments.episode import play_spec
    from causalplan.experiments.grid import iter_specs

    exp = load_config(config)
    played: list[dict[str, Any]] = []
    for i, spec in enumerate(iter_specs(exp)):
        if i >= stored:
            return
        if len(played) < templates:
            row = play_spec(spec)
            played.append(row)
            yield row
            continue
        row = dict(played[i % len(played)])  # of the same planner: the planners alternate, --templates is even
        row.update(episode_key=spec.key, run_index=spec.run_index, seed=spec.seed, axes=spec.axes)
        yield row


def bulk_write(store_url: str, config: Path, stored: int, templates: int, batch: int) -> float:
    """Register the experiment and insert ``stored`` rows, ``batch`` a transaction; returns the seconds it took."""
    import sqlalchemy as sa

    from causalplan.experiments import Store, load_config
    from causalplan.experiments.store import EPISODES

    exp = load_config(config)
    started = time.perf_counter()
    st = Store(store_url)
    st.register(exp)
    end = datetime.now(UTC)
    step = timedelta(days=1) / max(1, stored)
    rows: list[dict[str, Any]] = []

    def write() -> None:
        with st.engine.begin() as conn:
            conn.execute(sa.insert(EPISODES), rows)
        rows.clear()

    for i, record in enumerate(generated_rows(config, stored, templates)):
        row = st._row(exp.name, exp.config_hash, record)
        row["created_at"] = (end - (stored - i) * step).isoformat(timespec="milliseconds")
        rows.append(row)
        if len(rows) >= batch:
            write()
    if rows:
        write()
    st.close()
    return time.perf_counter() - started


def forget_last(store_url: str, config: Path, leave: int) -> None:
    """Delete the grid's last ``leave`` episodes (runs, with ``--paired``) from the store (what a resumed run played
    last time)."""
    import sqlalchemy as sa

    from causalplan.experiments import Store, load_config
    from causalplan.experiments.store import EPISODES

    exp = load_config(config)
    runs = int(exp.config.runs)
    labels = [p.label for p in exp.planners]
    keys = [f"wall_lamp/assembly/-/{run}/{label}" for run in range(runs - leave, runs) for label in labels]
    with Store(store_url) as st, st.engine.begin() as conn:
        conn.execute(sa.delete(EPISODES).where(EPISODES.c.experiment_id == exp.name, EPISODES.c.episode_key.in_(keys)))


def timed(cmd: list[str]) -> tuple[float, float, str]:
    """Wall seconds, peak RSS (MiB) and stdout of ``cmd`` run as a process of its own."""
    import tempfile

    with tempfile.TemporaryFile("w+") as out, tempfile.TemporaryFile("w+") as err:
        started = time.perf_counter()
        proc = subprocess.Popen(cmd, stdout=out, stderr=err, text=True)
        _, status, usage = os.wait4(proc.pid, 0)
        wall = time.perf_counter() - started
        proc.returncode = os.waitstatus_to_exitcode(status)
        out.seek(0)
        err.seek(0)
        if proc.returncode != 0:
            raise RuntimeError(f"{' '.join(cmd[:4])}… failed ({proc.returncode}): {err.read().strip()[-800:]}")
        return wall, usage.ru_maxrss / 1024, out.read()


def resume_probe(config: str, store: str) -> None:
    """A resumed run in this process (``--resume-probe``): it prints when the first new episode started."""
    from causalplan.experiments import executors, run_experiment
    from causalplan.experiments.episode import play_spec as real_play

    started = time.perf_counter()
    first: list[float] = []

    def noted(spec: Any) -> dict[str, Any]:
        if not first:
            first.append(time.perf_counter() - started)
            print(f"{FIRST_EPISODE} {first[0]:.3f}", flush=True)
        return real_play(spec)

    executors.play_spec = noted  # type: ignore[assignment]  # workers=1: played in this process, by the executor
    summary = run_experiment(config, store, workers=1, progress=False)
    print(json.dumps({"played": summary.played, "skipped": summary.skipped, "total": summary.total,
                      "wall_s": time.perf_counter() - started}))


def main(argv: Sequence[str] | None = None) -> int:
    from causalplan.limits import MAX_EPISODES

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=MAX_EPISODES, help="The grid's episodes (default 1,000,000).")
    ap.add_argument("--leave", type=int, default=64, help="Episodes of the grid left for a resumed run (default 64).")
    ap.add_argument("--store", help="A store URL or SQLite path (default DIR/million.sqlite).")
    ap.add_argument("--dir", default="million-store", help="Where the config (and the default store) go.")
    ap.add_argument("--templates", type=int, default=256, help="Episodes played for real, copied for the rest.")
    ap.add_argument("--batch", type=int, default=5000, help="Rows per INSERT transaction.")
    ap.add_argument("--no-measure", action="store_true", help="Write the store only.")
    ap.add_argument("--paired", action="store_true",
                    help="Two greedy planners (with and without the HCM prior), --episodes / 2 runs each, compared "
                         "in the report (its paired bootstrap and signed-rank test over every pair).")
    ap.add_argument("--measure-only", action="store_true",
                    help="Do not write: time the store a previous call wrote (its last --leave episodes are deleted "
                         "first, so that the resumed run has them to play again).")
    ap.add_argument("--report-rss-mib", type=float, default=REPORT_RSS_MIB,
                    help=f"The report's memory bound: its peak RSS above it fails the run (default {REPORT_RSS_MIB:g}).")
    ap.add_argument("--resume-probe", nargs=2, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.resume_probe:
        resume_probe(*args.resume_probe)
        return 0
    if not 1 <= args.episodes <= MAX_EPISODES:
        print(f"--episodes {args.episodes}: give 1 to {MAX_EPISODES:,} (a grid's largest size)", file=sys.stderr)
        return 2
    if not 0 <= args.leave < args.episodes:
        print(f"--leave {args.leave}: give 0 to {args.episodes - 1}", file=sys.stderr)
        return 2
    if args.templates < 1 or args.batch < 1:
        print("--templates and --batch: give at least 1", file=sys.stderr)
        return 2
    if args.paired and (args.templates % 2 or args.episodes % 2 or 2 * args.leave >= args.episodes):
        print("--paired: give an even --episodes and --templates, and --leave (runs) below --episodes / 2",
              file=sys.stderr)
        return 2
    from causalplan.experiments.store import store_url

    folder = Path(args.dir).resolve()
    folder.mkdir(parents=True, exist_ok=True)
    url = store_url(args.store or folder / "million.sqlite")
    from causalplan.redact import redact_password

    config = write_config(folder, args.episodes, paired=args.paired)
    stored = args.episodes - args.leave * len(planners(args.paired))
    print(f"load before: {uptime()}")
    if args.measure_only:
        forget_last(url, config, args.leave)
    else:
        seconds = bulk_write(url, config, stored, args.templates, args.batch)
        print(f"wrote {stored:,} episodes of experiment million ({args.episodes:,} in the grid) into "
              f"{redact_password(url)} in {seconds:.1f} s")
    print(f"config: {config}")
    print(f"resume: causalplan experiment run {config} --store {redact_password(url)}")
    if args.no_measure:
        return 0
    cli = [sys.executable, "-m", "causalplan"]
    wall, rss, _ = timed([*cli, "status", url])
    print(f"causalplan status: {wall:.2f} s, peak RSS {rss:.0f} MiB (target < 2 s)")
    wall, rss, out = timed([sys.executable, __file__, "--resume-probe", str(config), url])
    skip = next((float(line.split()[1]) for line in out.splitlines() if line.startswith(FIRST_EPISODE)), float("nan"))
    summary = json.loads(out.strip().splitlines()[-1])
    print(f"resumed run: skipped {summary['skipped']:,}, played {summary['played']}; first new episode after "
          f"{skip:.2f} s (target < 10 s), run {summary['wall_s']:.2f} s, process {wall:.2f} s, peak RSS {rss:.0f} MiB")
    report_dir = folder / "report"
    wall, rss, _ = timed([*cli, "report", url, "--out", str(report_dir)])
    print(f"causalplan report: {wall:.2f} s, peak RSS {rss:.0f} MiB (target < 60 s)")
    bounded = rss <= args.report_rss_mib
    print(f"report memory {'bounded' if bounded else 'NOT BOUNDED'}: peak RSS {rss:.0f} MiB "
          f"{'≤' if bounded else '>'} {args.report_rss_mib:g} MiB (--report-rss-mib; a report holding its "
          f"{args.episodes:,} rows as dicts needs about {ROW_KIB * args.episodes / 1024:,.0f} MiB)")
    print(f"load after: {uptime()}")
    return 0 if bounded else 1


if __name__ == "__main__":
    raise SystemExit(main())
