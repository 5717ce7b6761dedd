"""The runner's store writes at scale: finished episodes stored together (the store's ``flush_s``), each batch in
one transaction that releases their leases, claims of a few seconds of work per slot, and the synthetic ``sleep``
planner the scheduler benchmark plays (``benchmarks/scale_sim.py``). Every test runs on SQLite and PostgreSQL."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
from experiment_helpers import first_difference, lease_count, snapshot, stored_count, write_config

from causalplan.experiments import Store, load_config, run_experiment
from causalplan.experiments.executors import _Schedule
from causalplan.experiments.store import LeaseOwner, StoreOptions
from causalplan.planners.sleep import register_sleep_planner


@pytest.fixture(autouse=True)
def _sleep_planner() -> None:
    register_sleep_planner()


def _sleep_config(path: Path, runs: int, episode_s: float = 0.0, name: str = "sim") -> Path:
    return write_config(path, name=name, objects=["wall_lamp"], tasks=["assembly"],
                        planners=[{"name": "sleep", "options": {"episode_s": episode_s}}], runs=runs)


class _Counted:
    """Counts the store's add_episodes calls (transactions of finished episodes) and the episodes of each."""

    def __init__(self, st: Store):
        self.batches: list[int] = []
        real = st.add_episodes

        def add(experiment_id: str, config_hash: str, records: Any, **kwargs: Any) -> int:
            records = list(records)
            self.batches.append(len(records))
            return real(experiment_id, config_hash, records, **kwargs)

        st.add_episodes = add  # type: ignore[method-assign]


def test_a_run_stores_its_episodes_in_batches_and_releases_their_leases(tmp_path: Path, store_url: str) -> None:
    # a flush window longer than the run: every episode is stored by the last flush, in one transaction
    # (the old runner wrote one transaction per episode: 12 here)
    config = _sleep_config(tmp_path / "c.yaml", runs=12)
    st = Store(store_url, options=StoreOptions(flush_s=60))
    counted = _Counted(st)
    summary = run_experiment(load_config(config), st, workers=1, progress=False)
    assert summary.played == 12
    assert counted.batches == [12]
    assert stored_count(store_url) == 12 and lease_count(store_url) == 0
    st.close()


def test_flush_s_0_stores_each_episode_as_it_finishes(tmp_path: Path, store_url: str) -> None:
    config = _sleep_config(tmp_path / "c.yaml", runs=5)
    st = Store(store_url, options=StoreOptions(flush_s=0))
    counted = _Counted(st)
    seen: list[int] = []

    def note(spec: Any, record: dict[str, Any]) -> None:
        seen.append(stored_count(store_url))  # this one is stored already

    run_experiment(load_config(config), st, workers=1, progress=False, on_record=note)
    assert counted.batches == [1] * 5
    assert seen == [1, 2, 3, 4, 5]
    st.close()


class _StopAfter:
    """An executor that plays the episodes it takes in this process and raises KeyboardInterrupt after ``n``."""

    def __init__(self, n: int):
        self.n = n

    def run(self, source: Any) -> Any:
        from causalplan.experiments.episode import play_spec

        played = 0
        while not source.exhausted:
            for spec in source.take(1):
                if played == self.n:
                    raise KeyboardInterrupt
                played += 1
                yield spec, play_spec(spec)

    def close(self) -> None:
        pass


def test_an_interrupt_stores_the_finished_episodes_not_yet_flushed(tmp_path: Path, store_url: str) -> None:
    config = _sleep_config(tmp_path / "c.yaml", runs=10)
    st = Store(store_url, options=StoreOptions(flush_s=60))
    with pytest.raises(KeyboardInterrupt):
        run_experiment(load_config(config), st, executor=_StopAfter(4), progress=False)
    assert stored_count(store_url) == 4 and lease_count(store_url) == 0
    st.close()
    rest = run_experiment(load_config(config), store_url, workers=1, progress=False)
    assert (rest.skipped, rest.played) == (4, 6)


def test_on_record_is_called_once_the_episode_is_stored(tmp_path: Path, store_url: str) -> None:
    config = _sleep_config(tmp_path / "c.yaml", runs=6)
    st = Store(store_url, options=StoreOptions(flush_s=60))
    seen: list[tuple[str, int]] = []
    run_experiment(load_config(config), st, workers=1, progress=False,
                   on_record=lambda spec, record: seen.append((spec.key, stored_count(store_url))))
    assert [n for _, n in seen] == [6] * 6  # all stored by the last flush, then told
    assert sorted(k for k, _ in seen) == sorted(f"wall_lamp/assembly/-/{i}/sleep" for i in range(6))
    st.close()


def test_storing_releases_the_owners_leases_of_those_episodes_only(tmp_path: Path, store_url: str) -> None:
    config = load_config(_sleep_config(tmp_path / "c.yaml", runs=3))
    st = Store(store_url)
    st.register(config)
    me, other = LeaseOwner(), LeaseOwner()
    keys = [f"wall_lamp/assembly/-/{i}/sleep" for i in range(3)]
    assert st.claim(config.name, keys[:2], me, n=2).claimed == keys[:2]
    assert st.claim(config.name, keys[2:], other, n=1).claimed == keys[2:]
    from causalplan.experiments.episode import play_spec
    from causalplan.experiments.grid import expand

    record = play_spec(expand(config)[0])
    assert st.add_episodes(config.name, config.config_hash, [record], release=me.id) == 1
    assert [(r["episode_key"], r["owner"]) for r in st.leases(config.name)] == [(keys[1], me.id), (keys[2], other.id)]
    st.close()


def test_the_sleep_grid_gives_the_same_rows_whatever_the_worker_count(tmp_path: Path, store_url: str) -> None:
    config = _sleep_config(tmp_path / "c.yaml", runs=16, episode_s=0.01)
    one = tmp_path / "one.sqlite"
    run_experiment(load_config(config), one, workers=1, progress=False)
    run_experiment(load_config(config), store_url, workers=3, progress=False)
    a, b = snapshot(one), snapshot(store_url)
    assert len(a) == 16 and a == b, first_difference(a, b)
    settings = {r["planner_settings"]["episode_s"] for r in a}
    assert settings == {0.01}


def test_claims_hold_a_few_seconds_of_work_per_slot() -> None:
    plan = _Schedule(2, 4, lambda kind: None)  # type: ignore[arg-type,return-value]
    from causalplan.experiments.grid import EpisodeSpec

    spec = EpisodeSpec(key="k", object_ref="wall_lamp", object="wall_lamp", task="assembly", fault=None, run_index=0,
                       planner="sleep", planner_label="sleep", options={}, concurrency="process",
                       causal_model="expert", seed=1)
    plan._new_label(spec)
    assert plan.quota("sleep") == 4  # not seen yet: one per slot (2 × workers slots)
    plan.chunks["sleep"].update(0.5)  # half a second an episode: CLAIM_S / 0.5 = 4 per slot
    assert plan.claim_of("sleep") == 4 and plan.quota("sleep") == 16
    plan.chunks["sleep"].mean_s = 30.0  # slow: one per slot
    assert plan.claim_of("sleep") == 1 and plan.quota("sleep") == 4
    plan.chunks["sleep"].mean_s = 0.0001  # fast: a chunk (about 50 ms of work), at most 64
    assert plan.claim_of("sleep") == 64
    plan.chunks["sleep"].mean_s = 0.5
    plan.shared = True  # another run plays the grid too: a chunk a slot, so the two share the label's episodes
    assert plan.claim_of("sleep") == 1 and plan.quota("sleep") == 4
