"""An episode an executor could not play (its worker or node died on every try: ``SpecSource.lost``) is
reported and noted in the store, the rest of the grid is played, and a rerun plays exactly the missing ones.
Ray's side is in test_ray_faults.py; here an executor loses the first episode it is given."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

from experiment_helpers import write_config

from causalplan.experiments import Store, expand, load_config, run_experiment
from causalplan.experiments.episode import play_spec
from causalplan.experiments.executors import as_source
from causalplan.experiments.store.failures import failures


class LosesTheFirst:
    """Plays every episode in this process but the first, which it reports lost."""

    def __init__(self) -> None:
        self.lost: str | None = None

    def run(self, specs: Any) -> Iterator[tuple[Any, dict[str, Any]]]:
        source = as_source(specs)
        while not source.exhausted:
            batch = source.take(4)
            if not batch:
                source.wait()
            for spec in batch:
                if self.lost is None:
                    self.lost = spec.key
                    source.lost(spec, "WorkerCrashedError: the worker died (tried 3 times)")
                    continue
                yield spec, play_spec(spec)

    def close(self) -> None:
        pass


def test_a_lost_episode_is_reported_the_rest_played_and_a_rerun_plays_it(tmp_path: Path) -> None:
    config = write_config(tmp_path / "c.yaml", runs=1)
    exp, store = load_config(config), tmp_path / "s.sqlite"
    total = len(expand(exp))
    executor = LosesTheFirst()
    summary = run_experiment(exp, store, executor=executor, progress=False)
    assert summary.failed == [(executor.lost, "WorkerCrashedError: the worker died (tried 3 times)")]
    assert summary.played == total - 1 and Store(store).count() == total - 1
    assert [f["episode_key"] for f in failures(Store(store), exp.name)] == [executor.lost]
    assert Store(store).leases() == []
    rerun = run_experiment(load_config(config), store, workers=1, progress=False)
    assert (rerun.played, rerun.skipped, rerun.failed) == (1, total - 1, [])
    assert failures(Store(store), exp.name) == []  # stored since: no longer a failure


def test_a_lost_episode_of_an_evolving_chain_stops_its_chain_until_a_rerun(tmp_path: Path) -> None:
    config = write_config(tmp_path / "c.yaml", objects=["wall_lamp"], tasks=["troubleshooting"], runs=2,
                          planners=[{"name": "greedy", "options": {"evolve": True}}])
    exp, store = load_config(config), tmp_path / "s.sqlite"
    total = len(expand(exp))  # one chain: every episode of it
    summary = run_experiment(exp, store, executor=LosesTheFirst(), progress=False)
    [(key, reason)] = summary.failed
    assert key.startswith("wall_lamp/troubleshooting/")
    assert f"the {total - 1} later episodes of its chain wait for a rerun" in reason
    assert Store(store).count() == summary.played == 0
    rerun = run_experiment(load_config(config), store, workers=1, progress=False)
    assert rerun.played == total and Store(store).count() == total
