"""The store does not depend on the executor: in-process, process pool, threads and Ray agree."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
from experiment_helpers import REFERENCE_PLANNERS, first_difference, snapshot, write_config

from causalplan.experiments import load_config, run_experiment


def _grid(tmp_path: Path, **fields: object) -> Path:
    planners = [*REFERENCE_PLANNERS, {"name": "greedy", "label": "greedy (threads)", "concurrency": "thread"}]
    return write_config(tmp_path / "grid.yaml", objects=["wall_lamp", "desk_lamp"], planners=planners, **fields)


def test_local_executors_agree(tmp_path: Path) -> None:
    config = _grid(tmp_path, runs=2)
    a = run_experiment(load_config(config), tmp_path / "inline.sqlite", workers=1, progress=False)
    b = run_experiment(load_config(config), tmp_path / "pool.sqlite", workers=2, llm_concurrency=3, progress=False)
    assert a.played == b.played == a.total
    rows, pool = snapshot(tmp_path / "inline.sqlite"), snapshot(tmp_path / "pool.sqlite")
    assert rows == pool, first_difference(rows, pool)
    # thread-run greedy plays exactly what process-run greedy plays (same cell seed, same planner)
    by_key = {r["episode_key"]: r for r in rows}
    for key, r in by_key.items():
        if r["planner_label"] == "greedy (threads)":
            assert r["trajectory"] == by_key[key.replace("greedy (threads)", "greedy+hcm")]["trajectory"]


def test_an_episode_error_stops_the_run_and_keeps_what_finished(tmp_path: Path) -> None:
    from causalplan.experiments import EpisodeError, Store
    from causalplan.experiments import executors as ex

    config = write_config(tmp_path / "c.yaml", runs=1)  # in-process only: a deterministic order
    calls = {"n": 0}
    real = ex.play_spec

    def flaky(spec):  # type: ignore[no-untyped-def]
        calls["n"] += 1
        if calls["n"] == 7:
            raise RuntimeError("backend exploded")
        return real(spec)

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(ex, "play_spec", flaky)
        with pytest.raises(EpisodeError, match="backend exploded"):
            run_experiment(load_config(config), tmp_path / "s.sqlite", workers=1, progress=False)
    assert Store(tmp_path / "s.sqlite").count() == 6
    rest = run_experiment(load_config(config), tmp_path / "s.sqlite", workers=1, progress=False)
    assert rest.skipped == 6 and rest.played == rest.total - 6


#: The child of the Ray test: the run-time registration, then the grid on a local Ray instance.
_RAY_CHILD = """
import sys
from causalplan.experiments import load_config, run_experiment
from causalplan.planners import registry
from causalplan.planners.options import NoOptions
registry.register_planner("runtime-random", "causalplan.planners.random_planner:RandomPlanner", options=NoOptions)
summary = run_experiment(load_config(sys.argv[1]), sys.argv[2], executor="ray", progress=False)
print(summary.played, summary.total)
"""


@pytest.mark.slow
def test_ray_executor_matches_local(tmp_path: Path) -> None:
    """Also with a planner registered at run time (``register_planner``): Ray's worker processes get the
    driver's registrations with each task (before, they raised UnknownPlannerError). Ray runs in a child
    process in private network and process namespaces: it listens on loopback only (ray_helpers)."""
    pytest.importorskip("ray", reason="the Ray executor test needs ray (pip install 'causalplan[ray]')")
    from ray_helpers import env, private_network_prefix

    from causalplan.planners import registry
    from causalplan.planners.options import NoOptions

    prefix = private_network_prefix()
    if prefix is None:
        pytest.skip("no private network namespace can be made here (unshare -n): Ray would listen on every interface")
    # the registration does not outlive the test (tests/conftest.py)
    registry.register_planner("runtime-random", "causalplan.planners.random_planner:RandomPlanner", options=NoOptions)
    planners = [*REFERENCE_PLANNERS, {"name": "greedy", "label": "greedy (threads)", "concurrency": "thread"},
                {"name": "runtime-random"}]
    config = write_config(tmp_path / "grid.yaml", objects=["wall_lamp", "desk_lamp"], planners=planners, runs=1)
    run_experiment(load_config(config), tmp_path / "local.sqlite", workers=2, progress=False)
    proc = subprocess.run([*prefix, sys.executable, "-c", _RAY_CHILD, str(config), str(tmp_path / "ray.sqlite")],
                          capture_output=True, text=True, timeout=120, env=env())
    assert proc.returncode == 0, proc.stderr[-3000:]
    played, total = map(int, proc.stdout.split())
    assert played == total
    a, b = snapshot(tmp_path / "ray.sqlite"), snapshot(tmp_path / "local.sqlite")
    assert a == b, first_difference(a, b)
    assert any(r["planner_label"] == "runtime-random" for r in a)


@pytest.mark.parametrize("workers", [1, 2])
def test_every_episode_comes_back_even_when_all_in_flight_finish_together(tmp_path: Path, workers: int) -> None:
    from dataclasses import replace

    from causalplan.experiments import LocalExecutor, expand

    specs = expand(load_config(write_config(tmp_path / "c.yaml", runs=4)))
    # half on threads, half on processes (or inline): many tiny episodes finish in the same instant
    mixed = [replace(s, concurrency="thread") if i % 2 else s for i, s in enumerate(specs)]
    ex = LocalExecutor(workers=workers, llm_concurrency=2)
    try:
        keys = [spec.key for spec, _ in ex.run(mixed)]
    finally:
        ex.close()
    assert sorted(keys) == sorted(s.key for s in specs)


def test_the_last_episodes_of_a_grid_are_shared_out_among_the_workers(tmp_path: Path) -> None:
    """Fast episodes go to workers in chunks (about 50 ms of work); once the source is exhausted a chunk is at most
    a worker's share of what is left, so the end of a grid does not wait on one worker's long chunk."""
    import concurrent.futures as cf

    from causalplan.experiments import expand
    from causalplan.experiments.executors import ListSource, _Schedule

    specs = [s for s in expand(load_config(write_config(tmp_path / "c.yaml", runs=8))) if s.planner_label == "greedy"]
    assert len(specs) >= 12
    pool = cf.ThreadPoolExecutor(1)
    try:
        plan = _Schedule(2, 1, lambda kind: pool)
        source = ListSource(specs[:12])
        plan.refill(source)  # one per slot (4) until a time per episode is known
        label = specs[0].planner_label
        plan.chunks[label].mean_s = 0.005  # then 50 ms of work is ten episodes
        plan.refill(source)
        assert source.exhausted and len(plan.queues[label]) == 12
        sizes = [len(batch) for _, batch in plan.batches()]
        assert sizes == [6, 3, 2, 1], sizes  # before: 10 and 2; now at most half of what is left each
        assert sum(sizes) == 12
    finally:
        pool.shutdown()


def test_a_planners_warm_hook_runs_once_here_before_worker_processes_start(tmp_path: Path) -> None:
    """The local executor runs a planner's ``warm`` (POMCP: numba's cache filled) once in its own process before it
    makes the process pool, so worker processes load the compiled kernels instead of each compiling them."""
    from dataclasses import replace

    from causalplan.experiments import expand
    from causalplan.experiments.executors import ListSource, _Schedule
    from causalplan.planners.options import NoOptions
    from causalplan.planners.registry import planner_info, register_planner

    events: list[str] = []
    register_planner("warmed", "causalplan.planners.random_planner:RandomPlanner", options=NoOptions,
                     warm=lambda: events.append("warm"))
    specs = [replace(s, planner="warmed") for s in expand(load_config(write_config(tmp_path / "c.yaml", runs=2)))]

    def make_pool(kind: str) -> object:
        events.append(f"pool {kind}")
        return object()

    plan = _Schedule(2, 1, make_pool)  # type: ignore[arg-type]
    plan.refill(ListSource(specs))
    assert events == ["warm", "pool process"], events  # once, whatever the labels, and before the pool
    inline = _Schedule(1, 1, make_pool)  # type: ignore[arg-type]
    inline.refill(ListSource(specs))
    assert events == ["warm", "pool process"]  # one worker plays here: nothing to warm for others
    assert planner_info("pomcp").warm == planner_info("pomcp+hcm").warm == "causalplan.planners.pomcp:warm_kernels"


def test_this_process_plays_while_the_worker_processes_start(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """With 2 workers, the runner's process plays episodes of its own until the first chunk comes back from a worker
    (a second or so of imports each: a grid shorter than that was slower with 2 workers than with 1), and the
    records are those of a run in one process. Before, it played none."""
    from causalplan.experiments import executors

    played_here: list[str] = []
    real = executors.play_spec

    def here(spec: Any) -> dict[str, Any]:
        played_here.append(spec.key)
        return real(spec)

    monkeypatch.setattr(executors, "play_spec", here)
    config = write_config(tmp_path / "c.yaml", name="start", objects=["wall_lamp"], tasks=["assembly"],
                          planners=[{"name": "greedy"}], runs=40)
    two = tmp_path / "two.sqlite"
    summary = run_experiment(load_config(config), two, workers=2, progress=False)
    assert summary.played == 40
    # the first is played here before any worker could have answered (its spawn alone takes longer)
    assert 1 <= len(played_here) < 40, played_here
    one = tmp_path / "one.sqlite"
    monkeypatch.setattr(executors, "play_spec", real)
    run_experiment(load_config(config), one, workers=1, progress=False)
    a, b = snapshot(two), snapshot(one)
    assert a == b, first_difference(a, b)
