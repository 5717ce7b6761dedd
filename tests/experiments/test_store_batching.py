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
    assert plan.starting and plan.quota("sleep") == 5  # the workers starting: one per slot and one for this process
    plan.starting = False  # a worker's chunk came back
    assert plan.quota("sleep") == 4  # not seen yet: one per slot (2 × workers slots)
    plan.chunks["sleep"].update(0.5)  # half a second an episode: CLAIM_S / 0.5 = 8 per slot
    assert plan.claim_of("sleep") == 8 and plan.quota("sleep") == 32
    plan.chunks["sleep"].mean_s = 30.0  # slow: one per slot
    assert plan.claim_of("sleep") == 1 and plan.quota("sleep") == 4
    plan.chunks["sleep"].mean_s = 0.0001  # fast: a chunk (about 50 ms of work), at most 64
    assert plan.claim_of("sleep") == 64
    plan.chunks["sleep"].mean_s = 0.5
    plan.shared = True  # another run plays the grid too: a chunk a slot, so the two share the label's episodes
    assert plan.claim_of("sleep") == 1 and plan.quota("sleep") == 4


class _Statements:
    """The statements sent on a store's engine (SQLAlchemy's ``before_cursor_execute``: an executemany is one)."""

    def __init__(self, st: Store):
        import sqlalchemy as sa

        self.sent: list[str] = []
        sa.event.listen(st.engine, "before_cursor_execute",
                        lambda conn, cursor, statement, *rest: self.sent.append(statement))

    def of(self, do: Any) -> list[str]:
        """The first words of the statements ``do()`` sends, without the transaction's own (SQLite's BEGIN, the
        write lock PostgreSQL's transactions take)."""
        self.sent.clear()
        do()
        return [s.split()[0].upper() for s in self.sent
                if not s.upper().startswith("BEGIN") and "pg_advisory_xact_lock" not in s]


def test_a_claim_reads_each_window_and_the_clock_in_one_statement(tmp_path: Path, store_url: str) -> None:
    """A claim of keys partly stored, partly leased by a live run: one SELECT (stored keys, leases and the database's
    clock together) and the INSERT of the new leases. Before: three SELECTs (the clock, the stored, the leased)."""
    exp = load_config(_sleep_config(tmp_path / "c.yaml", runs=6))
    st = Store(store_url)
    st.register(exp)
    run_experiment(exp, st, workers=1, progress=False, limit=2)
    from causalplan.experiments.grid import expand

    keys = [s.key for s in expand(exp)]
    other = LeaseOwner(token="other-run")
    assert st.claim(exp.name, keys[2:3], other, n=1).claimed == keys[2:3]
    me = LeaseOwner(token="me")
    statements = _Statements(st)
    sent = statements.of(lambda: setattr(statements, "claim", st.claim(exp.name, keys, me, n=2)))
    claim = statements.claim  # type: ignore[attr-defined]
    assert (claim.stored, claim.busy, claim.claimed) == (keys[:2], keys[2:3], keys[3:5])
    assert [s for s in sent if s == "SELECT"] == ["SELECT"] and sent.count("INSERT") == 1, sent
    # heartbeats: one UPDATE that reads the clock itself (before: a SELECT of the clock, then the UPDATE)
    assert statements.of(lambda: st.heartbeat(me)) == ["UPDATE"]
    st.close()


def test_a_batch_of_episodes_can_carry_the_runs_heartbeat(tmp_path: Path, store_url: str) -> None:
    """``add_episodes(..., release=owner, beat=True)`` refreshes the heartbeat of the owner's other leases in the
    batch's transaction (the background thread's heartbeat rides on a store write instead of one of its own)."""
    import sqlalchemy as sa

    from causalplan.experiments.grid import expand
    from causalplan.experiments.store import LEASES

    exp = load_config(_sleep_config(tmp_path / "c.yaml", runs=3))
    st = Store(store_url)
    st.register(exp)
    me = LeaseOwner(token="me")
    keys = [s.key for s in expand(exp)]
    assert st.claim(exp.name, keys, me, n=3).claimed == keys
    with st.engine.begin() as conn:  # the leases' heartbeats a minute old
        conn.execute(sa.update(LEASES).values(heartbeat_at=LEASES.c.heartbeat_at - 60))
    record = _played_record(tmp_path, keys[0])
    statements = _Statements(st)
    assert statements.of(lambda: st.add_episodes(exp.name, "h", [record], release=me.id, beat=True)) == [
        "INSERT", "DELETE", "UPDATE"]
    with st.engine.connect() as conn:
        now = st.db_now(conn)
        ages = [now - row.heartbeat_at for row in conn.execute(sa.select(LEASES))]
    assert len(ages) == 2 and all(age < 30 for age in ages), ages
    st.close()


def _played_record(tmp_path: Path, key: str) -> dict[str, Any]:
    """The stored row of episode ``key`` of the 3-run sleep grid, played in a store of its own."""
    exp = load_config(_sleep_config(tmp_path / "c.yaml", runs=3))
    other = Store(tmp_path / "played.sqlite")
    run_experiment(exp, other, workers=1, progress=False)
    [row] = [r for r in other.episodes(exp.name) if r["episode_key"] == key]
    other.close()
    return row


def test_episodes_that_finish_slowly_are_stored_a_few_at_a_time(tmp_path: Path, store_url: str) -> None:
    """The background thread stores a batch once its oldest episode has waited ``flush_s`` and FLUSH_MIN are
    waiting, or once the oldest has waited FLUSH_WAITS × ``flush_s``: episodes that finish every few flush periods
    are not each a transaction (before: every ``flush_s``, whatever was waiting — one episode at a time here)."""
    from causalplan.experiments.leasing import LeaseSource

    exp = load_config(_sleep_config(tmp_path / "c.yaml", runs=3))
    st = Store(store_url, options=StoreOptions(flush_s=0.5))
    source = LeaseSource(st, exp.name, [], config_hash="h")
    try:
        assert not source._flush_due(1e9)  # nothing waiting
        source._since, source._results = 100.0, [object()] * 2  # type: ignore[list-item]
        assert not source._flush_due(100.4)  # not flush_s yet
        assert not source._flush_due(100.6)  # flush_s, but fewer than FLUSH_MIN: waits
        assert not source._flush_due(100.0 + LeaseSource.FLUSH_WAITS * 0.5 - 0.01)
        assert source._flush_due(100.0 + LeaseSource.FLUSH_WAITS * 0.5)  # the longest wait
        source._results = [object()] * LeaseSource.FLUSH_MIN  # type: ignore[list-item]
        assert not source._flush_due(100.4) and source._flush_due(100.5)  # enough: stored after flush_s
    finally:
        source._results = []
        source.close()
        st.close()
