"""The scheduler and the store at many workers: synthetic episodes of a fixed duration (a sleep, so that 64
workers fit on 2 cores) played through the real runner, leases and store.

- The episodes: planner ``sleep`` (:mod:`causalplan.planners.sleep`: random play after ``--episode-s`` seconds
  of sleep), one object's assembly task, ``--episodes`` runs (default: 8 per worker, at least 64). The runner is
  :func:`~causalplan.experiments.run_experiment` with the local executor (worker processes) or, with
  ``--executor ray``, the Ray executor on a local Ray instance of as many CPUs as workers.
- Efficiency: episodes per second over the middle half of the episodes (from the first quarter that reached the
  runner to the third: none of the workers has run out of work) over the ideal ``workers / episode_s``; and over the whole
  run. The local executor's worker processes are started and warmed (one episode each) before the timed run
  (``--cold``: inside it, as ``experiment run`` starts them: 64 interpreters take a minute on 2 loaded cores).
- Store round trips: counted on the store's engine, in the runner's process (the only one that talks to the
  store here): every statement sent (SQLAlchemy's ``before_cursor_execute``; an ``executemany`` is one), every
  BEGIN PostgreSQL is sent, every COMMIT and ROLLBACK, every liveness ping of a pooled connection. Per episode:
  over the same middle half, and over the whole run (with the start: migrations, registration, the first claims,
  and the end: releasing the leases).
- CPU per episode: of the runner's process (every thread: scheduling, collecting results, the store's client); of
  the store's client: the runner's CPU time inside the store's operations (every thread: the heartbeat's too); and,
  on a PostgreSQL server this benchmark started, of the server (its processes, those that ended too).

    .venv/bin/python benchmarks/scale_sim.py [--workers 1,2,4,8,16,32,64] [--store URL] [--episodes N]
        [--episode-s 0.5] [--executor local|ray] [--cold] [--json]

Without ``--store`` it measures a fresh SQLite file and a fresh database on a throw-away PostgreSQL server on a
unix socket (``tests/pg_helpers.py``, the tests' own; skipped with the reason when no server can be started).
With ``--store URL`` each worker count plays a new experiment (a fresh name) on that store; nothing is deleted.
``--json`` prints one JSON object per worker count and database.

Targets: efficiency ≥ 0.9 at 64 workers on PostgreSQL and at 8 on SQLite; ≤ 2 store round trips per episode in
steady state. The machine's load (``uptime``) is printed beside the figures: a loaded machine starts workers slowly.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import ExitStack, contextmanager
from pathlib import Path
from typing import Any

import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).resolve().parent))  # _machine, beside this file
from _machine import uptime  # noqa: E402

sys.path.insert(0, str(ROOT / "tests"))  # the tests' throw-away PostgreSQL server (pg_helpers)

DEFAULT_WORKERS = (1, 2, 4, 8, 16, 32, 64)


def write_config(folder: Path, name: str, episodes: int, episode_s: float) -> Path:
    path = folder / f"{name}.yaml"
    path.write_text(yaml.safe_dump({
        "name": name, "objects": ["wall_lamp"], "tasks": ["assembly"],
        "planners": [{"name": "sleep", "options": {"episode_s": episode_s}}], "runs": episodes, "seed": 29,
    }))
    return path


class StoreMeter:
    """Round trips and CPU time of a store, counted on its engine (see the module docstring)."""

    def __init__(self, store: Any):
        import sqlalchemy as sa

        self.round_trips = 0
        self.cpu_s = 0.0
        self._lock = threading.Lock()
        engine = store.engine
        postgres = engine.dialect.name == "postgresql"

        def count(*_: Any) -> None:
            with self._lock:
                self.round_trips += 1

        sa.event.listen(engine, "before_cursor_execute", count)
        sa.event.listen(engine, "commit", count)
        sa.event.listen(engine, "rollback", count)
        if postgres:  # psycopg sends BEGIN on its own before a transaction's first statement (SQLite's is a statement)
            sa.event.listen(engine, "begin", count)
        ping = engine.dialect.do_ping

        def counted_ping(dbapi_connection: Any) -> bool:
            count()
            return bool(ping(dbapi_connection))

        engine.dialect.do_ping = counted_ping  # type: ignore[method-assign]
        retry = store._retry

        def timed(*args: Any, **kwargs: Any) -> Any:
            started = time.thread_time()
            try:
                return retry(*args, **kwargs)
            finally:
                spent = time.thread_time() - started
                with self._lock:
                    self.cpu_s += spent

        store._retry = timed


def _ticks(pid: int) -> float:
    """CPU seconds of process ``pid`` and of its children it has reaped."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return 0.0
    return sum(int(v) for v in fields[11:15]) / os.sysconf("SC_CLK_TCK")


def server_cpu_s(postmaster: int | None) -> float | None:
    """The CPU of a PostgreSQL server: its postmaster (with the backends it reaped) and its live backends."""
    if postmaster is None:
        return None
    total = _ticks(postmaster)
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                ppid = int((entry / "stat").read_text().rsplit(")", 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                continue
            if ppid == postmaster:
                fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
                total += sum(int(v) for v in fields[11:13]) / os.sysconf("SC_CLK_TCK")
    return total


def warm_executor(folder: Path, workers: int) -> Any:
    """A local executor whose pool of worker processes is started (spawned, causalplan imported, one episode
    played in each) before the run it is given to: the run's figures are those of the scheduler and the store,
    not of starting 64 interpreters on 2 cores (which the whole-run figures of ``--cold`` include)."""
    import concurrent.futures as cf
    import multiprocessing

    from causalplan.experiments import expand, load_config
    from causalplan.experiments.executors import LocalExecutor, _worker_init, play_chunk
    from causalplan.planners.registry import runtime_registrations

    class Warm(LocalExecutor):
        def __init__(self) -> None:
            super().__init__(workers)
            self._warm: cf.ProcessPoolExecutor | None = None
            if workers == 1:  # played in the runner's process: nothing to start
                return
            self._warm = cf.ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn"),
                                                initializer=_worker_init, initargs=(os.getpid(), runtime_registrations()))
            specs = expand(load_config(write_config(folder, f"warm{workers}", workers, 1.0)))
            for fut in [self._warm.submit(play_chunk, [spec]) for spec in specs]:  # each sleeps 1 s: one per process
                fut.result()

        def _pool(self, kind: str, size: int | None = None) -> Any:
            if kind == "process" and self._warm is not None:
                pool, self._warm = self._warm, None
                self._pools.append(pool)
                return pool
            return super()._pool(kind, size)

    return Warm()


class Stamped:
    """An executor that notes when each result reaches the runner (and the store round trips by then): the
    throughput of the scheduler, which the store's writes (gathered for ``flush_s``) do not quantise."""

    def __init__(self, inner: Any, meter: StoreMeter, stamps: list[tuple[float, int]]):
        self.inner, self.meter, self.stamps = inner, meter, stamps
        self.workers = getattr(inner, "workers", None)

    def run(self, specs: Any) -> Iterator[Any]:
        for result in self.inner.run(specs):
            self.stamps.append((time.perf_counter(), self.meter.round_trips))
            yield result

    def close(self) -> None:
        self.inner.close()


def measure(config: Path, store_url: str, workers: int, episode_s: float, executor: str,
            postmaster: int | None, folder: Path, cold: bool) -> dict[str, Any]:
    from causalplan.experiments import Store, load_config, run_experiment

    st = Store(store_url)
    meter = StoreMeter(st)
    stamps: list[tuple[float, int]] = []

    exp = load_config(config)
    from causalplan.experiments.executors import LocalExecutor

    if executor == "ray":
        from causalplan.experiments.ray_executor import RayExecutor

        inner: Any = RayExecutor(workers)
    else:
        inner = LocalExecutor(workers) if cold else warm_executor(folder, workers)
    kwargs: dict[str, Any] = {"executor": Stamped(inner, meter, stamps)}
    server_before = server_cpu_s(postmaster)
    cpu_before = meter.cpu_s
    runner_before = time.process_time()
    started = time.perf_counter()
    summary = run_experiment(exp, st, progress=False, **kwargs)
    wall = time.perf_counter() - started
    runner_cpu = time.process_time() - runner_before
    server_after = server_cpu_s(postmaster)
    n = len(stamps)
    a, b = stamps[n // 4], stamps[(3 * n) // 4]
    steady_n = (3 * n) // 4 - n // 4
    rate = steady_n / (b[0] - a[0]) if b[0] > a[0] else float("nan")
    ideal = workers / episode_s if episode_s > 0 else float("inf")
    rows = st.episodes(exp.name, with_trajectory=True)
    st.close()
    from causalplan.experiments.store import comparable

    # what the episodes played, without the experiment's name (a fresh one per worker count) and timings
    played = [{k: v for k, v in comparable(r).items() if k not in ("experiment_id", "config_hash")} for r in rows]
    digest = hashlib.sha256(json.dumps(played, sort_keys=True, default=str).encode()).hexdigest()[:16]
    return {
        "workers": workers,
        "store": "postgresql" if store_url.startswith("postgresql") else store_url.split(":", 1)[0],
        "executor": executor,
        "episodes": summary.played,
        "episode_s": episode_s,
        "wall_s": round(wall, 3),
        "episodes_per_s": round(rate, 3),
        "ideal_per_s": round(ideal, 3),
        "efficiency": round(min(rate / ideal, 1.0) if ideal else 0.0, 4),
        "efficiency_whole_run": round(min(summary.played / wall / ideal, 1.0) if ideal else 0.0, 4),
        "round_trips_per_episode": round((b[1] - a[1]) / max(1, steady_n), 3),
        "round_trips_per_episode_whole_run": round(meter.round_trips / max(1, summary.played), 3),
        "store_cpu_ms_per_episode": round(1000 * (meter.cpu_s - cpu_before) / max(1, summary.played), 3),
        "runner_cpu_ms_per_episode": round(1000 * runner_cpu / max(1, summary.played), 3),
        "server_cpu_ms_per_episode": None if server_before is None or server_after is None else
        round(1000 * (server_after - server_before) / max(1, summary.played), 3),
        "results_digest": digest,
    }


@contextmanager
def postgres_server() -> Iterator[tuple[Callable[[], str], int | None]]:
    """The tests' throw-away PostgreSQL server (unix socket only): a maker of fresh databases and its postmaster pid."""
    from pg_helpers import find_server

    server = find_server()
    if isinstance(server, str):
        raise RuntimeError(server)
    server.init()
    server.start()
    try:
        pid = int((server.data / "postmaster.pid").read_text().split()[0])
        yield server.create_database, pid
    finally:
        server.remove()


@contextmanager
def local_ray(workers: int) -> Iterator[None]:
    import ray

    ray.init(address="local", num_cpus=workers, include_dashboard=False, logging_level="ERROR",
             _node_ip_address="127.0.0.1")
    try:
        yield
    finally:
        ray.shutdown()


#: Set in the benchmark's copy that runs in a private network namespace (Ray listens there, on loopback only).
_NETNS = "CAUSALPLAN_SCALE_SIM_NETNS"


def _in_private_network(argv: list[str]) -> int:
    """Run this benchmark again in a private network namespace with loopback only (``unshare -n``, as
    ``scale_out.py`` runs Ray): Ray's servers then cannot listen on any other address. PostgreSQL is reached
    through its unix socket, which the namespace does not hide."""
    import shutil
    import subprocess

    unshare, ip = shutil.which("unshare"), shutil.which("ip")
    if unshare is None or ip is None:
        print("--executor ray: no unshare / ip to confine Ray to loopback", file=sys.stderr)
        return 2
    env = {**os.environ, _NETNS: "1", "RAY_USAGE_STATS_ENABLED": "0"}
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT / "src"), *filter(None, [os.environ.get("PYTHONPATH")])])
    for user in ([], ["-r"]):
        cmd = [unshare, *user, "-n", "sh", "-c", f'{ip} link set lo up && exec "$@"', "sh", sys.executable, __file__, *argv]
        proc = subprocess.run(cmd, env=env, timeout=24 * 3600)
        if proc.returncode != 1 or user:
            return proc.returncode
    return 1


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workers", default=",".join(map(str, DEFAULT_WORKERS)),
                    help="Worker counts, comma-separated (default 1,2,4,8,16,32,64).")
    ap.add_argument("--store", help="A store URL or SQLite path (default: a fresh SQLite file and a fresh PostgreSQL database).")
    ap.add_argument("--episodes", type=int, help="Episodes per worker count (default: 8 per worker, at least 64).")
    ap.add_argument("--episode-s", type=float, default=0.5, help="Seconds each episode sleeps (default 0.5).")
    ap.add_argument("--executor", choices=("local", "ray"), default="local")
    ap.add_argument("--cold", action="store_true",
                    help="Start the local worker processes inside the timed run (default: before it, warmed).")
    ap.add_argument("--skip-postgres", action="store_true", help="Without --store: SQLite only.")
    ap.add_argument("--json", action="store_true", help="One JSON object per worker count and database.")
    args = ap.parse_args(argv)
    try:
        counts = [int(w) for w in args.workers.split(",") if w.strip()]
        if not counts or min(counts) < 1:
            raise ValueError
    except ValueError:
        print(f"--workers {args.workers}: give positive whole numbers separated by commas (1,8,64)", file=sys.stderr)
        return 2
    if args.episodes is not None and args.episodes < 4:
        print(f"--episodes {args.episodes}: give at least 4", file=sys.stderr)
        return 2
    if not 0 < args.episode_s <= 3600:
        print(f"--episode-s {args.episode_s}: give seconds above 0, at most 3600", file=sys.stderr)
        return 2

    if args.executor == "ray" and os.environ.get(_NETNS) != "1":
        return _in_private_network(list(sys.argv[1:] if argv is None else argv))
    from causalplan.planners.sleep import register_sleep_planner

    register_sleep_planner()
    say = (lambda text: print(text, file=sys.stderr)) if args.json else print
    say(f"load before: {uptime()}")
    with tempfile.TemporaryDirectory(prefix="causalplan-scale-sim-") as tmp, ExitStack() as stack:
        folder = Path(tmp)
        databases: list[tuple[str, Callable[[int], str], int | None]] = []
        if args.store:
            from causalplan.experiments.store import store_url

            url = store_url(args.store)
            databases.append((url.split(":", 1)[0], lambda w: url, None))
        else:
            databases.append(("sqlite", lambda w: f"sqlite:///{folder / f'sim{w}.sqlite'}", None))
            if not args.skip_postgres:
                try:
                    make_db, pid = stack.enter_context(postgres_server())
                    databases.append(("postgresql", lambda w: make_db(), pid))
                except Exception as exc:
                    say(f"PostgreSQL: skipped: {type(exc).__name__}: {exc}")
        if not args.json:
            print(f"\n{'database':11s} {'workers':>7s} {'episodes':>8s} {'episodes/s':>10s} {'ideal':>7s} "
                  f"{'efficiency':>10s} {'(whole)':>7s} {'trips/ep':>8s} {'(whole run)':>11s} {'store CPU ms/ep':>15s} "
                  f"{'server CPU ms/ep':>16s} {'wall s':>7s}")
        for db_name, url_for, pid in databases:
            for workers in counts:
                episodes = args.episodes or max(64, 8 * workers)
                name = f"sim-{db_name}-{workers}-{os.getpid()}-{time.monotonic_ns() % 10**6}"
                config = write_config(folder, name, episodes, args.episode_s)
                with ExitStack() as ray_stack:
                    if args.executor == "ray":
                        ray_stack.enter_context(local_ray(workers))
                    out = measure(config, url_for(workers), workers, args.episode_s, args.executor, pid, folder,
                                  args.cold)
                if args.json:
                    print(json.dumps(out), flush=True)
                else:
                    server = "-" if out["server_cpu_ms_per_episode"] is None else f"{out['server_cpu_ms_per_episode']:.2f}"
                    print(f"{db_name:11s} {workers:7d} {out['episodes']:8d} {out['episodes_per_s']:10.2f} "
                          f"{out['ideal_per_s']:7.1f} {out['efficiency']:10.3f} {out['efficiency_whole_run']:7.3f} "
                          f"{out['round_trips_per_episode']:8.2f} "
                          f"{out['round_trips_per_episode_whole_run']:11.2f} {out['store_cpu_ms_per_episode']:15.2f} "
                          f"{server:>16s} {out['wall_s']:7.1f}", flush=True)
    say(f"load after: {uptime()}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
