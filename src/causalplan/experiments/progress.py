"""Where a grid stands, read from its store alone (``causalplan status``, the report's partial-grid banner).

Per experiment: episodes stored of the grid's total (:func:`grid_size`, from the stored config), the runs
holding leases now (per host and process: how many episodes, the age of their last heartbeat, stale or
not), the episodes stored per minute over the last minutes with an ETA, and the episodes that failed
(their worker or node died on every try; :mod:`causalplan.experiments.store.failures`) and are still not
stored. Nothing here writes to the store.

Times: episodes carry the UTC time the run that stored them wrote them (each host's clock), and the rate is
taken against this machine's clock, so a host whose clock is off shifts it by as much; heartbeat ages are
taken on the clock the store keeps lease times on (the database's, where the store reads it).
"""

from __future__ import annotations

import time
from collections import defaultdict
from dataclasses import dataclass, field
from datetime import UTC, datetime
from typing import Any

from causalplan.experiments.store import Store
from causalplan.experiments.store.failures import failures
from causalplan.experiments.store.leases import owner_gone
from causalplan.experiments.store.progress import stored_by_planner, stored_counts, stored_times
from causalplan.llm.meter import Spend

#: The window (seconds) of the rate and the ETA.
RATE_WINDOW_S = 300.0


def grid_size(config: dict[str, Any]) -> int | None:
    """How many episodes the grid of a stored experiment config has (None: it cannot tell, e.g. a planner
    not installed here decides whether it plays once per causal model)."""
    try:
        objects = [o["name"] for o in config["objects"]]
        tasks = [str(t) for t in config["tasks"]]
        planners = config["planners"]
        runs = int(config["runs"])
        faults = config["faults"]
    except (KeyError, TypeError, ValueError):
        return None
    models: dict[str, Any] = config.get("causal_models") or {}
    total = 0
    for obj in objects:
        for task in tasks:
            cells = len(faults.get(obj, ())) if task == "troubleshooting" else 1
            n_models = len(models.get(f"{obj}/{task}", [None]))
            for p in planners:
                uses_hcm = _uses_hcm(str(p.get("name"))) if n_models > 1 else False
                if uses_hcm is None:
                    return None
                total += cells * runs * (n_models if uses_hcm else 1)
    return total


def _uses_hcm(planner: str) -> bool | None:
    from causalplan.errors import CausalplanError
    from causalplan.planners.registry import planner_info

    try:
        return bool(planner_info(planner).uses_hcm)
    except (CausalplanError, KeyError, ValueError):
        return None


def grid_line(stored: int, total: int | None) -> str:
    """``62 of 204 episodes; partial``, ``204 of 204 episodes``, or ``62 stored episodes`` (total unknown)."""
    if total is None:
        return f"{stored:,} stored episodes"
    return f"{stored:,} of {total:,} episodes" + ("; partial" if stored < total else "")


@dataclass
class Holder:
    """A run holding leases: its host (identity: :func:`~causalplan.processes.host_id`) and pid, how many
    episodes, its heartbeat's age, stale or not, and ``gone``: it ran on this very host (machine, boot, pid
    namespace) and its process is gone — its leases are taken over at once, whatever their heartbeat says."""

    host: str
    pid: int
    owner: str
    episodes: int
    heartbeat_age_s: float
    stale: bool
    gone: bool = False

    @property
    def alive(self) -> bool:
        """Whether the run may still be playing: neither stale nor gone."""
        return not (self.stale or self.gone)


@dataclass
class Failure:
    key: str
    error: str
    host: str
    failed_at: str


@dataclass
class ExperimentStatus:
    id: str
    config_hash: str
    stored: int
    total: int | None
    holders: list[Holder] = field(default_factory=list)
    per_minute: list[int] = field(default_factory=list)  # episodes stored in each of the last minutes, oldest first
    rate_per_min: float | None = None  # over the window (or since the first episode, if later)
    eta_s: float | None = None
    failures: list[Failure] = field(default_factory=list)
    #: what the experiment's LLM requests paid (every run; None: a store without the table) and the USD the whole
    #: grid would cost at that rate: paid × the LLM episodes of the grid ÷ those stored (None: unknown yet)
    spend: Spend | None = None
    projected_usd: float | None = None

    @property
    def complete(self) -> bool:
        return self.total is not None and self.stored >= self.total

    @property
    def playing(self) -> bool:
        """Whether a live run holds a lease of the grid (:attr:`Holder.alive`): without one, no rate or ETA holds."""
        return any(h.alive for h in self.holders)

    @property
    def hosts(self) -> dict[str, list[Holder]]:
        by: dict[str, list[Holder]] = defaultdict(list)
        for h in self.holders:
            by[h.host].append(h)
        return dict(sorted(by.items()))


def store_status(
    store: Store, experiment: str | None = None, *, now: float | None = None, window_s: float = RATE_WINDOW_S,
    stale_after_s: float | None = None,
) -> list[ExperimentStatus]:
    """The status of every experiment of ``store`` (or of ``experiment``), in the order they were created.
    ``now``: this machine's clock (episodes' times); lease ages are taken on the store's own clock."""
    stale_after_s = _stale_after_s(store) if stale_after_s is None else stale_after_s
    lease_clock = _lease_clock(store) if now is None else now
    now = time.time() if now is None else now
    experiments = [e for e in store.experiments() if experiment is None or e.id == experiment]
    counts = stored_counts(store)
    leases = store.leases()
    out = []
    for e in experiments:
        status = ExperimentStatus(e.id, e.config_hash, counts.get(e.id, 0), grid_size(e.config))
        status.holders = _holders([r for r in leases if r["experiment_id"] == e.id], lease_clock, stale_after_s)
        _rate(status, stored_times(store, e.id, since=_iso(now - window_s)), now, window_s, _first(store, e.id))
        status.failures = [Failure(r["episode_key"], r["error"], r["host"], r["failed_at"]) for r in failures(store, e.id)]
        _spend(store, status, e.config)
        out.append(status)
    return out


def _spend(store: Store, status: ExperimentStatus, config: dict[str, Any]) -> None:
    """The experiment's LLM spend and its projection over the grid's LLM episodes (see :class:`ExperimentStatus`)."""
    try:
        status.spend = store.spend(status.id)
    except Exception:  # a store written before the spend table (read without migrating)
        return
    names = {str(p.get("name")) for p in config.get("planners", []) if isinstance(p, dict)}
    llm_planners = {name for name in names if _asks_llm(name)}
    if not status.spend.calls or not llm_planners:
        return
    stored = sum(n for planner, n in stored_by_planner(store, status.id).items() if planner in llm_planners)
    total = grid_size({**config, "planners": [p for p in config.get("planners", []) if isinstance(p, dict)
                                              and str(p.get("name")) in llm_planners]})
    if stored and total and not status.spend.unpriced:
        status.projected_usd = status.spend.cost_usd * max(total, stored) / stored


def _asks_llm(planner: str) -> bool:
    from causalplan.errors import CausalplanError
    from causalplan.planners.registry import planner_info

    try:
        return bool(planner_info(planner).llm)
    except (CausalplanError, KeyError, ValueError):
        return False


def _stale_after_s(store: Store) -> float:
    """The heartbeat age past which a lease is taken over: the store's option where it declares one."""
    value = getattr(getattr(store, "options", None), "lease_stale_s", None)
    if value is not None:
        return float(value)
    from causalplan.experiments.leasing import LeaseSource

    return float(getattr(LeaseSource, "STALE_AFTER_S", 60.0))


def _lease_clock(store: Store) -> float:
    """Now, on the clock the store's lease times use: the database's where the store reads it (``db_now``)."""
    db_now = getattr(store, "db_now", None)
    if db_now is None:
        return time.time()
    with store.engine.connect() as conn:
        return float(db_now(conn))


def _holders(rows: list[dict[str, Any]], now: float, stale_after_s: float) -> list[Holder]:
    by: dict[str, list[dict[str, Any]]] = defaultdict(list)
    for r in rows:
        by[r["owner"]].append(r)
    holders = []
    for owner, group in by.items():
        age = now - max(float(r["heartbeat_at"]) for r in group)
        host, pid = str(group[0]["host"]), int(group[0]["pid"])
        holders.append(Holder(host, pid, owner, len(group), max(0.0, age), age > stale_after_s,
                              gone=owner_gone(host, pid, owner)))
    return sorted(holders, key=lambda h: (h.host, h.pid, h.owner))


def _first(store: Store, experiment_id: str) -> str | None:
    times = stored_times(store, experiment_id, since=None, first_only=True)
    return times[0] if times else None


def _rate(status: ExperimentStatus, times: list[str], now: float, window_s: float, first: str | None) -> None:
    """Episodes per minute over the window (from the first episode, when that is later), per minute, and the ETA."""
    stamps = [_epoch(t) for t in times]
    minutes = max(1, int(window_s // 60))
    status.per_minute = [sum(1 for t in stamps if now - 60 * (i + 1) < t <= now - 60 * i) for i in reversed(range(minutes))]
    if first is None:
        return
    span = min(window_s, max(now - _epoch(first), 1.0))
    status.rate_per_min = 60.0 * len(stamps) / span
    left = None if status.total is None else max(0, status.total - status.stored)
    if left == 0:
        status.eta_s = 0.0
    elif left is not None and status.rate_per_min > 0 and status.playing:  # no live run: no end to foresee
        status.eta_s = 60.0 * left / status.rate_per_min


def _iso(epoch: float) -> str:
    """The store's time format (:func:`~causalplan.experiments.store.now_iso`), which sorts as text."""
    return datetime.fromtimestamp(epoch, UTC).isoformat(timespec="milliseconds")


def _epoch(text: str) -> float:
    try:
        return datetime.fromisoformat(text).timestamp()
    except ValueError:
        return 0.0
