"""The Ray executor's replays of an episode whose worker or node died come after a growing wait
(:data:`~causalplan.experiments.ray_executor.RETRY_DELAY`), not at once.

Ray itself is replaced by a fake that keeps Ray's semantics where they matter here: a task made with
``max_retries=n`` whose worker dies is run again by Ray at once, up to n times, and then ``ray.get`` raises
``WorkerCrashedError``; time is a fake clock that only ``ray.wait``'s timeout and ``time.sleep`` move. Before,
the executor left the replays to Ray (``max_retries=retries``): every try of an episode came at the same moment,
so a lost node's episodes burnt their tries before Ray stopped sending work to it."""

from __future__ import annotations

import sys
import types
from pathlib import Path
from typing import Any

import pytest
from experiment_helpers import write_config

from causalplan.experiments import expand, load_config
from causalplan.experiments import ray_executor as rx
from causalplan.experiments.executor_base import ListSource
from causalplan.experiments.grid import EpisodeSpec


class _Clock:
    def __init__(self) -> None:
        self.now = 1000.0

    def monotonic(self) -> float:
        return self.now

    def sleep(self, seconds: float) -> None:
        assert seconds >= 0
        self.now += seconds


class _FakeRay:
    """Tasks end at once; an episode's first ``deaths[key]`` tries die (their worker crashed)."""

    class RayError(Exception):
        pass

    class RayTaskError(RayError):
        pass

    class WorkerCrashedError(RayError):
        pass

    def __init__(self, clock: _Clock, deaths: dict[str, int]):
        self.clock = clock
        self.deaths = dict(deaths)
        self.tries: dict[str, list[float]] = {}  # episode key -> the fake time of each try
        self.exceptions = types.SimpleNamespace(RayError=self.RayError, RayTaskError=self.RayTaskError,
                                                WorkerCrashedError=self.WorkerCrashedError)
        self._outcome: dict[int, Any] = {}
        self._refs = 0
        self.cancelled: list[int] = []
        self.b_dead = False  # node b declared dead (by Ray's health check)
        self.hang: set[str] = set()  # episodes whose first try never ends (on node b, cut off from the network)

    def is_initialized(self) -> bool:
        return True

    def cluster_resources(self) -> dict[str, float]:
        return {"CPU": 2.0}

    def put(self, value: Any) -> Any:
        return value

    def cancel(self, ref: int, force: bool = False) -> None:
        self.cancelled.append(ref)

    def nodes(self) -> list[dict[str, Any]]:
        return [{"NodeID": "head", "NodeManagerAddress": "10.0.0.1", "Alive": True},
                {"NodeID": "b", "NodeManagerAddress": "10.0.0.2", "Alive": not self.b_dead}]

    def remote(self, *, num_cpus: float, max_retries: int, retry_exceptions: bool) -> Any:
        fake = self

        def wrap(fn: Any) -> Any:
            def submit(spec: EpisodeSpec, registrations: Any) -> int:
                fake._refs += 1
                for _ in range(max_retries + 1):  # Ray's own retries: at once, on the same moment
                    fake.tries.setdefault(spec.key, []).append(fake.clock.now)
                    if spec.key in fake.hang:
                        fake.hang.discard(spec.key)
                        break  # no outcome: never done
                    if fake.deaths.get(spec.key, 0) > 0:
                        fake.deaths[spec.key] -= 1
                        fake._outcome[fake._refs] = fake.WorkerCrashedError("The worker died unexpectedly")
                        continue
                    fake._outcome[fake._refs] = {"episode_key": spec.key}
                    break
                return fake._refs

            return types.SimpleNamespace(remote=submit)

        return wrap

    def wait(self, refs: list[int], num_returns: int = 1, timeout: float | None = None) -> tuple[list[int], list[int]]:
        ended = [r for r in refs if r in self._outcome]
        if ended:  # every task has ended but those that hang
            return ended[:num_returns], [r for r in refs if r not in ended[:num_returns]]
        assert timeout is not None, "waited for ever on a task that never ends"
        self.clock.sleep(timeout)
        if self.clock.now >= 1030:  # Ray's health check declares node b dead half a minute in
            self.b_dead = True
        return [], refs

    def get(self, ref: int) -> Any:
        outcome = self._outcome.pop(ref)
        if isinstance(outcome, BaseException):
            raise outcome
        return outcome


@pytest.fixture
def specs(tmp_path: Path) -> list[EpisodeSpec]:
    config = write_config(tmp_path / "g.yaml", objects=["flashlight"], tasks=["troubleshooting"],
                          planners=[{"name": "greedy"}], runs=1)
    return list(expand(load_config(config)))[:3]


def _executor(monkeypatch: pytest.MonkeyPatch, deaths: dict[str, int], retries: int) -> tuple[rx.RayExecutor, _FakeRay]:
    clock = _Clock()
    fake = _FakeRay(clock, deaths)
    monkeypatch.setitem(sys.modules, "ray", fake)
    monkeypatch.setattr(rx, "time", clock)
    return rx.RayExecutor(address=None, retries=retries), fake


def test_the_delay_schedule_grows_and_is_capped() -> None:
    delays = [rx.RETRY_DELAY.before(n) for n in range(1, 8)]
    assert delays == [5.0, 10.0, 20.0, 40.0, 60.0, 60.0, 60.0]
    # the default two replays are spread over more than 5 s (a lost node burnt them within ~5 s)
    assert rx.RETRY_DELAY.before(1) + rx.RETRY_DELAY.before(2) == 15.0


def test_replays_wait_longer_each_time_and_the_record_is_kept(monkeypatch: pytest.MonkeyPatch,
                                                               specs: list[EpisodeSpec]) -> None:
    dying = specs[0].key
    executor, fake = _executor(monkeypatch, {dying: 2}, retries=2)
    source = ListSource(specs)
    results = list(executor.run(source))
    assert sorted(spec.key for spec, _ in results) == sorted(s.key for s in specs)
    assert source.lost_episodes == []
    start = fake.tries[dying][0]
    # tried at once, then 5 s after the first death, then 10 s after the second (the fake tasks take no time)
    assert [t - start for t in fake.tries[dying]] == [0.0, 5.0, 15.0]
    assert all(len(fake.tries[s.key]) == 1 for s in specs[1:])


def test_an_episode_that_dies_on_every_try_is_lost_after_its_waits(monkeypatch: pytest.MonkeyPatch,
                                                                   specs: list[EpisodeSpec]) -> None:
    dying = specs[1].key
    executor, fake = _executor(monkeypatch, {dying: 10}, retries=3)
    source = ListSource(specs)
    results = list(executor.run(source))
    assert sorted(spec.key for spec, _ in results) == sorted(s.key for s in specs if s.key != dying)
    assert [spec.key for spec, _ in source.lost_episodes] == [dying]
    assert "WorkerCrashedError: The worker died unexpectedly (tried 4 times)" in source.lost_episodes[0][1]
    start = fake.tries[dying][0]
    assert [t - start for t in fake.tries[dying]] == [0.0, 5.0, 15.0, 35.0]


def test_no_retries_means_one_try_and_no_wait(monkeypatch: pytest.MonkeyPatch, specs: list[EpisodeSpec]) -> None:
    dying = specs[0].key
    executor, fake = _executor(monkeypatch, {dying: 1}, retries=0)
    source = ListSource(specs)
    list(executor.run(source))
    assert fake.tries[dying] == [fake.tries[dying][0]] and [s.key for s, _ in source.lost_episodes] == [dying]
    assert "(tried 1 time)" in source.lost_episodes[0][1]


def test_episodes_are_claimed_half_the_places_at_a_time(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    """A claim is a round trip to the store: the executor takes episodes from its source when half its places in
    flight are free, not one each time an episode ends (which made 6.6 store round trips an episode on Ray)."""
    config = write_config(tmp_path / "g.yaml", objects=["flashlight"], tasks=["troubleshooting"],
                          planners=[{"name": "greedy"}, {"name": "random"}], runs=4)
    specs = list(expand(load_config(config)))
    assert len(specs) >= 24

    class Counting(ListSource):
        def __init__(self, specs: list[EpisodeSpec]):
            super().__init__(specs)
            self.takes: list[int] = []

        def take(self, n: int, quota: Any = None) -> list[EpisodeSpec]:
            self.takes.append(n)
            return super().take(n, quota)

    executor, _ = _executor(monkeypatch, {}, retries=2)
    source = Counting(specs)
    played = [spec.key for spec, _ in executor.run(source)]
    assert sorted(played) == sorted(spec.key for spec in specs)  # every episode, once
    half = executor.in_flight // 2
    assert executor.in_flight == 4 and source.takes[0] == 4 and all(n >= half for n in source.takes)
    assert len(source.takes) <= 1 + -(-(len(specs) - 4) // half)  # one claim per half a window, not per episode


def test_a_task_of_a_node_cut_off_is_played_again_once_the_node_is_declared_dead(
        monkeypatch: pytest.MonkeyPatch, specs: list[EpisodeSpec]) -> None:
    """A node cut off from the network: Ray declares it dead, but its task never fails (the driver waits for its
    answer for ever). Once a node is declared dead, a task in flight then that has not come back within
    DEAD_NODE_GRACE_S is cancelled and played again after RETRY_DELAY. Before, the run waited for ever (the fake
    asserts on a wait without a timeout)."""
    stuck = specs[1].key
    executor, fake = _executor(monkeypatch, {}, retries=2)
    fake.hang.add(stuck)
    source = ListSource(specs)
    results = list(executor.run(source))
    assert sorted(spec.key for spec, _ in results) == sorted(s.key for s in specs)
    assert source.lost_episodes == [] and len(fake.cancelled) == 1
    first, second = fake.tries[stuck]
    # declared dead at 1030 (seen within NODE_CHECK_S), given up DEAD_NODE_GRACE_S later, replayed 5 s after that
    assert 1030 + rx.DEAD_NODE_GRACE_S + rx.RETRY_DELAY.before(1) <= second <= (
        1030 + rx.NODE_CHECK_S + rx.DEAD_NODE_GRACE_S + rx.RETRY_DELAY.before(1) + 1), (first, second)
    assert all(len(fake.tries[s.key]) == 1 for s in specs if s.key != stuck)


def test_without_replays_left_a_task_of_a_node_cut_off_is_lost_and_the_run_ends(
        monkeypatch: pytest.MonkeyPatch, specs: list[EpisodeSpec]) -> None:
    stuck = specs[0].key
    executor, fake = _executor(monkeypatch, {}, retries=0)
    fake.hang.add(stuck)
    source = ListSource(specs)
    results = list(executor.run(source))
    assert sorted(spec.key for spec, _ in results) == sorted(s.key for s in specs[1:])
    [(lost, reason)] = source.lost_episodes
    assert lost.key == stuck and "declared dead" in reason and "10.0.0.2" in reason, reason
