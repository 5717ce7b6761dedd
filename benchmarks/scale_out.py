"""How a POMCP grid scales out: episodes per second with 1 and 2 local workers and with Ray on 1 and 2 CPUs,
each on SQLite and on PostgreSQL, and what the store costs per episode.

- The grid: pomcp+hcm (``--simulations``, default 4096: about 13 ms an episode here) on four lamps,
  troubleshooting, every fault, ``--runs`` runs (default 32: 768 episodes, about 10 s in one process; a grid
  shorter than a worker process's start, a second or so, cannot gain from workers). A warm-up run first fills
  numba's on-disk cache, so no worker compiles during a measurement.
- Throughput: ``run_experiment`` into a fresh store; episodes per second over the second half of the
  episodes stored (the steady rate: worker processes start and load numba's kernels during the first ones),
  and over the whole run with its start (store, worker processes; the Ray instance is started before).
  Ray runs in a child process inside private network and process namespaces (``unshare -n``): it listens
  on loopback only. PostgreSQL is a throw-away cluster in a temp folder on a
  unix socket (``initdb``; as root, run as the ``postgres`` user); without it, or without psycopg, those rows
  are skipped with the reason.
- CPU per episode (load-independent, unlike the rates): this process (runner, store client; the episodes too
  with 1 worker), the worker processes (their start included: they are reaped when the pool shuts down) and the
  PostgreSQL server (its processes' times from /proc); a worker's start measured alone (a fresh interpreter that
  imports what a worker imports and loads the cached kernels); from these, the store's and runner's share of the
  CPU and the 2 / 1 ratio two idle cores would allow.
- Store overhead: the runner and the store alone, with the episodes' records replayed by an executor that
  plays nothing (claims, one transaction per episode, lease release): time per episode over the second
  half, in ms and as a share of a 20 ms episode and of the measured mean episode time.

    .venv/bin/python benchmarks/scale_out.py [--runs 32] [--simulations 4096] [--skip-ray] [--skip-postgres]

Targets on 2 cores: store overhead under 5 % of a 20 ms episode on both databases; 2 workers ≥ 1.8 × one.
Two POMCP processes at once run 8.5–15 % slower each here than one alone (``pomcp_speed.py``, alone and two at once:
shared cache and memory bandwidth), and the runner's process needs some of the two cores: that bounds 2 / 1 near
1.7× on this machine.
Timings on a shared machine are noisy: the load (``uptime``) is printed beside them.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).resolve().parent))  # _machine, beside this file
from _machine import uptime  # noqa: E402

OBJECTS = ["wall_lamp", "desk_lamp", "flashlight", "kerosene_lamp"]


def write_config(folder: Path, runs: int, simulations: int, name: str = "scale-out") -> Path:
    path = folder / f"{name}.yaml"
    path.write_text(yaml.safe_dump({
        "name": name, "objects": OBJECTS, "tasks": ["troubleshooting"],
        "planners": [{"name": "pomcp+hcm", "options": {"simulations": simulations}}], "runs": runs, "seed": 3,
    }))
    return path


# ----- PostgreSQL: a throw-away cluster on a unix socket ------------------------------------------------
def _pg_bin(name: str) -> str | None:
    found = shutil.which(name)
    if found:
        return found
    versions = sorted(Path("/usr/lib/postgresql").glob(f"*/bin/{name}"))
    return str(versions[-1]) if versions else None


@contextlib.contextmanager
def postgres(folder: Path) -> Iterator[str]:
    """A PostgreSQL server in ``folder`` listening on a unix socket only; yields a SQLAlchemy URL of a fresh database."""
    initdb, pg_ctl, createdb = (_pg_bin(n) for n in ("initdb", "pg_ctl", "createdb"))
    if not (initdb and pg_ctl and createdb):
        raise RuntimeError("PostgreSQL's initdb / pg_ctl are not installed")
    data, sock = folder / "pgdata", folder / "pgsock"
    data.mkdir(parents=True)
    sock.mkdir()
    as_user: list[str] = []
    if os.geteuid() == 0:  # initdb refuses root
        as_user = ["runuser", "-u", "postgres", "--"]
        folder.chmod(0o755)
        folder.parent.chmod(0o755)
        shutil.chown(data, "postgres")
        shutil.chown(sock, "postgres")
    port = "5438"
    subprocess.run([*as_user, initdb, "-D", str(data), "-A", "trust", "-U", "postgres"], check=True,
                   capture_output=True, timeout=120)
    subprocess.run([*as_user, pg_ctl, "-D", str(data), "-l", str(sock / "server.log"), "-w", "-o",
                    f"-k {sock} -c listen_addresses='' -p {port}", "start"], check=True, capture_output=True,
                   timeout=120)
    try:
        yield f"postgresql+psycopg://postgres@/postgres?host={sock}&port={port}"
    finally:
        subprocess.run([*as_user, pg_ctl, "-D", str(data), "-m", "fast", "-w", "stop"], capture_output=True, timeout=120)


def fresh_database(url: str, name: str) -> str:
    import sqlalchemy as sa

    engine = sa.create_engine(url, isolation_level="AUTOCOMMIT")
    with engine.connect() as conn:
        conn.execute(sa.text(f'DROP DATABASE IF EXISTS "{name}"'))
        conn.execute(sa.text(f'CREATE DATABASE "{name}"'))
    engine.dispose()
    return url.replace("/postgres?", f"/{name}?", 1)


# ----- the measurements ----------------------------------------------------------------------------------
def _children_cpu() -> float:
    """CPU seconds of this process's reaped children (the worker processes, once their pool is shut down)."""
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def server_cpu(pgdata: Path | None) -> float:
    """CPU seconds the PostgreSQL server has used so far: the postmaster, its reaped children (backends of
    closed connections) and its live ones, from /proc (0.0 without a server or /proc)."""
    if pgdata is None:
        return 0.0
    try:
        postmaster = int((pgdata / "postmaster.pid").read_text().split()[0])
        tick = os.sysconf("SC_CLK_TCK")
        total = 0
        for stat in Path("/proc").glob("[0-9]*/stat"):
            try:
                fields = stat.read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            pid, ppid = int(stat.parent.name), int(fields[1])
            if pid == postmaster:
                total += sum(int(f) for f in fields[11:15])  # utime stime cutime cstime
            elif ppid == postmaster:
                total += int(fields[11]) + int(fields[12])
        return total / tick
    except (OSError, ValueError, IndexError):
        return 0.0


def timed_run(config: Path, store: str, pgdata: Path | None = None, **kwargs: Any) -> dict[str, float]:
    """One run into ``store``: its wall time (with the start: store, workers), the episodes played, the mean
    episode time and the rate over the second half of the episodes stored, the rate over the whole run, and
    CPU seconds per episode of this process (``cpu``: runner, store client, and the episodes when it plays
    them itself), of the worker processes (``cpu_workers``, start included) and of the database server."""
    from causalplan.experiments import load_config, run_experiment

    elapsed: list[float] = []
    stamps: list[float] = []

    def note(spec: Any, record: dict[str, Any]) -> None:
        stamps.append(time.perf_counter())
        elapsed.append(float(record["elapsed_s"]))

    start, cpu, children, server = time.perf_counter(), time.process_time(), _children_cpu(), server_cpu(pgdata)
    summary = run_experiment(load_config(config), store, progress=False, on_record=note, **kwargs)
    wall, cpu = time.perf_counter() - start, time.process_time() - cpu
    children, server = _children_cpu() - children, server_cpu(pgdata) - server
    # the second half of the episodes: every worker has started and loaded numba's compiled kernels
    half = stamps[len(stamps) // 2:]
    steady = (len(half) - 1) / (half[-1] - half[0]) if len(half) > 1 and half[-1] > half[0] else 0.0
    late = elapsed[len(elapsed) // 2:]
    n = max(1, summary.played)
    return {"wall": wall, "played": summary.played, "mean": sum(late) / max(1, len(late)), "rate": steady,
            "overall": summary.played / wall, "cpu": cpu / n, "cpu_workers": children / n, "cpu_server": server / n}


def worker_start_cpu() -> tuple[float, float]:
    """(wall, CPU) seconds of a fresh interpreter that imports what a worker process imports to play an episode
    and loads the POMCP kernels from numba's cache: what every worker process pays before its first episode."""
    child = ("import time, resource; t = time.perf_counter(); from causalplan.experiments.episode import play_spec;"
             "from causalplan.objects import load_object; from causalplan.planners import run_episode;"
             "from causalplan.planners.pomcp import pomcp_hcm_planner; from causalplan.pomdp import make_problems;"
             "p = make_problems(load_object('wall_lamp'), 'troubleshooting')[0];"
             "run_episode(p, pomcp_hcm_planner(simulations=16), seed=0);"
             "r = resource.getrusage(resource.RUSAGE_SELF); print(time.perf_counter() - t, r.ru_utime + r.ru_stime)")
    t0 = time.perf_counter()
    out = subprocess.run([sys.executable, "-c", child], capture_output=True, text=True, check=True, timeout=600)
    wall = time.perf_counter() - t0
    return wall, float(out.stdout.split()[1])


class Replay:
    """An executor that plays nothing: it hands back the records of a finished store (the store's own cost)."""

    def __init__(self, records: dict[str, dict[str, Any]]):
        self.records = records

    def run(self, specs: Any) -> Iterator[tuple[Any, dict[str, Any]]]:
        from causalplan.experiments.executors import as_source

        source = as_source(specs)
        while not source.exhausted:
            batch = source.take(16)
            if not batch:
                source.wait()
            for spec in batch:
                yield spec, self.records[spec.key]

    def close(self) -> None:
        pass


def store_overhead_ms(config: Path, records: dict[str, dict[str, Any]], store: str,
                      pgdata: Path | None = None) -> tuple[float, float, float]:
    """Milliseconds per episode of the runner and the store alone: wall time over the second half of the
    episodes, this process's CPU time over the whole run and the database server's (load-independent)."""
    out = timed_run(config, store, pgdata, executor=Replay(records))
    return (1000 / out["rate"] if out["rate"] else float("nan")), 1000 * out["cpu"], 1000 * out["cpu_server"]


def ray_case(config: Path, store: str, cpus: int) -> dict[str, Any]:
    """Run in a child (private network namespace): a Ray instance with ``cpus`` CPUs, then the timed run."""
    import ray

    ray.init(address="local", num_cpus=cpus, include_dashboard=False, logging_level="ERROR")
    try:
        return timed_run(config, store, executor="ray")
    finally:
        ray.shutdown()


def run_ray_child(config: Path, store: str, cpus: int) -> dict[str, float] | str:
    unshare, ip = shutil.which("unshare"), shutil.which("ip")
    if unshare is None or ip is None:
        return "skipped: no unshare / ip to confine Ray to loopback"
    env = {k: v for k, v in os.environ.items() if k != "RAY_ADDRESS"}
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT / "src"), *filter(None, [env.get("PYTHONPATH")])])
    env["RAY_USAGE_STATS_ENABLED"] = "0"
    for user in ([], ["-r"]):
        cmd = [unshare, *user, "-n", "-p", "-f", "--mount-proc", "sh", "-c", f'{ip} link set lo up && exec "$@"', "sh",
               sys.executable, __file__, "--ray-child", json.dumps([str(config), store, cpus])]
        proc = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=1800)
        if proc.returncode == 0:
            return json.loads(proc.stdout.strip().splitlines()[-1])
        if "unshare" not in proc.stderr:
            return f"failed: {proc.stderr.strip().splitlines()[-1] if proc.stderr.strip() else proc.returncode}"
    return "skipped: no private network namespace can be made here"


def main(argv: Sequence[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=32)
    ap.add_argument("--simulations", type=int, default=4096)
    ap.add_argument("--skip-ray", action="store_true")
    ap.add_argument("--skip-postgres", action="store_true")
    ap.add_argument("--ray-child", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.ray_child:
        config, store, cpus = json.loads(args.ray_child)
        print(json.dumps(ray_case(Path(config), store, int(cpus))))
        return

    from causalplan.experiments import Store, expand, load_config

    with tempfile.TemporaryDirectory(prefix="causalplan-scale-out-") as tmp:
        folder = Path(tmp)
        config = write_config(folder, args.runs, args.simulations)
        n = len(expand(load_config(config)))
        print(f"grid: pomcp+hcm ({args.simulations} simulations), {len(OBJECTS)} lamps, troubleshooting, every fault, "
              f"{args.runs} runs: {n} episodes")
        print(f"load before: {uptime()}")
        # warm-up: numba's cache filled, and the records the overhead measurement replays
        warm = folder / "warm.sqlite"
        timed_run(config, str(warm), workers=1)
        records = {r["episode_key"]: r for r in Store(warm).episodes()}
        mean_s = timed_run(write_config(folder, 1, args.simulations, "probe"), str(folder / "probe.sqlite"), workers=1)["mean"]

        databases: list[tuple[str, Any]] = [("SQLite", None)]
        pg_error = None
        stack = contextlib.ExitStack()
        if not args.skip_postgres:
            try:
                import psycopg  # noqa: F401

                databases.append(("PostgreSQL", stack.enter_context(postgres(folder / "pg"))))
            except Exception as exc:
                pg_error = f"{type(exc).__name__}: {exc}"
        with stack:
            pgdata = {"SQLite": None, "PostgreSQL": folder / "pg" / "pgdata"}
            print(f"\n{'executor':24s} {'database':11s} {'episodes/s':>11s} {'mean episode ms':>16s} "
                  f"{'with start: episodes/s':>23s} {'wall s':>7s}   CPU ms an episode: {'runner':>6s} {'workers':>7s} "
                  f"{'database':>8s} {'total':>6s}")
            rates: dict[tuple[str, str], float] = {}
            cpus: dict[tuple[str, str], dict[str, float]] = {}
            cases: list[tuple[str, dict[str, Any] | None]] = [
                ("local, 1 worker", {"workers": 1}), ("local, 2 workers", {"workers": 2}),
                ("ray, 1 CPU", None), ("ray, 2 CPUs", None),
            ]
            for db_name, base in databases:
                for i, (label, kwargs) in enumerate(cases):
                    if base is None:
                        store = f"sqlite:///{folder / f'run{i}.sqlite'}"
                    else:
                        store = fresh_database(base, f"run{i}")
                    if kwargs is not None:
                        out = timed_run(config, store, pgdata[db_name], **kwargs)
                    elif args.skip_ray:
                        continue
                    else:
                        child = run_ray_child(config, store, 1 if "1 CPU" in label else 2)
                        if isinstance(child, str):
                            print(f"{label:24s} {db_name:11s} {child}")
                            continue
                        out = child
                    rates[(label, db_name)] = out["rate"]
                    cpus[(label, db_name)] = out
                    total = out["cpu"] + out.get("cpu_workers", 0.0) + out.get("cpu_server", 0.0)
                    print(f"{label:24s} {db_name:11s} {out['rate']:11.1f} {1000 * out['mean']:16.1f} "
                          f"{out['overall']:23.1f} {out['wall']:7.1f}   {'':18s} {1000 * out['cpu']:6.2f} "
                          f"{1000 * out.get('cpu_workers', 0.0):7.2f} {1000 * out.get('cpu_server', 0.0):8.2f} "
                          f"{1000 * total:6.2f}")
            if pg_error:
                print(f"{'(all)':24s} {'PostgreSQL':11s} skipped: {pg_error}")
            print()
            for db_name, _ in databases:
                one, two = rates.get(("local, 1 worker", db_name)), rates.get(("local, 2 workers", db_name))
                if one and two:
                    print(f"{db_name}: 2 local workers / 1 = {two / one:.2f}× (target ≥ 1.8×)")
                r1, r2 = rates.get(("ray, 1 CPU", db_name)), rates.get(("ray, 2 CPUs", db_name))
                if r1 and r2:
                    print(f"{db_name}: Ray 2 CPUs / 1 = {r2 / r1:.2f}×")
            start_wall, start_cpu = worker_start_cpu()
            print(f"\na worker process's start (imports + numba's cached kernels + a tiny episode): {start_wall:.2f} s wall, "
                  f"{start_cpu:.2f} s CPU")
            print("where the CPU of 2 local workers goes, per episode, against 1 worker (CPU time: load-independent, "
                  "unlike the rates; the 1-worker run plays in this process, which the warm-up already warmed):")
            for db_name, _ in databases:
                one_c, two_c = cpus.get(("local, 1 worker", db_name)), cpus.get(("local, 2 workers", db_name))
                if not (one_c and two_c):
                    continue
                n = two_c["played"]
                start = 2 * start_cpu / n
                serial = two_c["cpu"] + two_c["cpu_server"]  # the runner, the store client and the database
                total = two_c["cpu"] + two_c["cpu_workers"] + two_c["cpu_server"]
                one_total = one_c["cpu"] + one_c["cpu_server"]
                bound = one_total * n / max(total * n / 2, serial * n, 1e-9)
                print(f"  {db_name:11s} workers {1000 * two_c['cpu_workers']:.2f} ms (of which their start "
                      f"{1000 * start:.2f} ms: 2 × {start_cpu:.2f} s over {n} episodes; the rest: episodes, their first-time "
                      f"costs in a fresh process, pickling), runner + store client {1000 * two_c['cpu']:.2f} ms, database "
                      f"server {1000 * two_c['cpu_server']:.2f} ms; total {1000 * total:.2f} ms against {1000 * one_total:.2f} "
                      f"ms with 1 worker; store and runner {100 * serial / total:.1f} % of the CPU; on 2 idle cores "
                      f"2 / 1 ≤ {bound:.2f}×")
            print(f"\nstore overhead per episode (runner + store, records replayed; mean episode {1000 * mean_s:.1f} ms "
                  "played in this process):")
            for db_name, base in databases:
                store = f"sqlite:///{folder / 'replay.sqlite'}" if base is None else fresh_database(base, "replay")
                ms, cpu_ms, server_ms = store_overhead_ms(config, records, store, pgdata[db_name])
                print(f"  {db_name:11s} {ms:6.2f} ms = {100 * ms / 20:.1f} % of a 20 ms episode "
                      f"({100 * ms / (1000 * mean_s):.1f} % of this grid's) (target < 5 %); "
                      f"CPU of this process {cpu_ms:.2f} ms an episode, of the database server {server_ms:.2f} ms")
        print(f"\nload after: {uptime()}")


if __name__ == "__main__":
    main()
