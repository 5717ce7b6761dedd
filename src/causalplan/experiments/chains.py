"""Evolving planners in a grid: each chain's episodes are played one after the other.

A chain (:attr:`EpisodeSpec.chain <causalplan.experiments.grid.EpisodeSpec.chain>`) is the
episodes of one evolving planner variant on one object, task and causal model, in
``chain_index`` order. :class:`ChainLeaseSource` hands the runner's executor the independent
episodes as :class:`~causalplan.experiments.leasing.LeaseSource` does, plus, for each chain, only
its next episode — with the causal model carrying the evidence of the chain's stored episodes
(:class:`~causalplan.planners.evolve.EvolvedModel`) — and only once the one before is stored.
So the executor never plays two episodes of one chain at once, while different chains play
in parallel. Resuming (or another run on the same store having played some) reads the stored
episodes of each chain back, in order, to rebuild its evidence.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

from causalplan.experiments.grid import EpisodeSpec
from causalplan.experiments.leasing import LeaseSource
from causalplan.experiments.store import Store
from causalplan.planners.evolve import EvidenceCounts


@dataclass
class Chain:
    specs: list[EpisodeSpec]  # in chain order
    position: int = 0  # the next episode to play
    counts: EvidenceCounts = field(default_factory=EvidenceCounts)
    in_flight: bool = False

    @property
    def done(self) -> bool:
        return self.position >= len(self.specs)

    @property
    def head(self) -> EpisodeSpec:
        return self.specs[self.position]

    def advance(self, trajectory: Sequence[Any]) -> None:
        self.counts.add_episode(trajectory)
        self.position += 1
        self.in_flight = False

    def ready(self) -> EpisodeSpec:
        """The head, carrying the evidence so far."""
        spec = self.head
        return spec.with_model(self.counts.model(spec.hcm))


def chains_of(specs: Sequence[EpisodeSpec]) -> dict[str, Chain]:
    by: dict[str, list[EpisodeSpec]] = {}
    for s in specs:
        if s.chain is not None:
            by.setdefault(s.chain, []).append(s)
    return {name: Chain(sorted(group, key=lambda s: s.chain_index)) for name, group in by.items()}


class ChainLeaseSource(LeaseSource):
    """A :class:`LeaseSource` for a grid with evolving planners (see the module docstring).

    ``specs`` is the whole grid (stored episodes too: the chains' evidence is rebuilt from them),
    ``todo`` what is left to play.
    """

    def __init__(
        self, store: Store, experiment_id: str, specs: Sequence[EpisodeSpec], todo: Sequence[EpisodeSpec], *,
        limit: int | None = None, config_hash: str | None = None,
    ):
        super().__init__(store, experiment_id, [s for s in todo if s.chain is None], limit=limit,
                         config_hash=config_hash)
        self.chains = chains_of(specs)
        self._by_key = {s.key: c for c in self.chains.values() for s in c.specs}
        self._waiting: list[str] = []  # chain heads another run holds
        self._last_wait_check = 0.0
        todo_keys = {s.key for s in todo}
        stored = [s.key for c in self.chains.values() for s in c.specs if s.key not in todo_keys]
        trajectories = self._trajectories(stored)
        for chain in self.chains.values():
            while not chain.done and chain.head.key in trajectories:
                chain.advance(trajectories[chain.head.key])

    def _trajectories(self, keys: Sequence[str]) -> dict[str, list[Any]]:
        if not keys:
            return {}
        return {r["episode_key"]: r["trajectory"] or [] for r in self.store.episodes(self.experiment_id, keys=keys)}

    @property
    def exhausted(self) -> bool:
        chains_done = all(c.done for c in self.chains.values())
        return (self._left == 0) or (super().exhausted and chains_done)

    def take(self, n: int, quota: Callable[[str], int] | None = None) -> list[EpisodeSpec]:
        out = super().take(n, quota) if self._todo or self._busy else []
        n_left = n - len(out)
        if self._left == 0 or n_left <= 0:
            return out
        heads = [c.head.key for c in self.chains.values() if not c.done and not c.in_flight]
        if not heads:
            return out
        now = time.monotonic()
        if set(heads) <= set(self._waiting) and now - self._last_wait_check < self.POLL_S:
            return out
        self._last_wait_check = now
        n_chain = n_left if self._left is None else min(n_left, self._left)
        claim = self.store.claim(
            self.experiment_id, heads, self.owner, n=n_chain, stale_after_s=self.stale_after_s, release=self._stored
        )
        self._stored = []
        if claim.stored:  # another run played them: learn from its records, their successors come next time
            trajectories = self._trajectories(claim.stored)
            for key in claim.stored:
                self._by_key[key].advance(trajectories.get(key, []))
            self.by_others += len(claim.stored)
        self._waiting = list(claim.busy)
        for key in claim.claimed:
            chain = self._by_key[key]
            chain.in_flight = True
            out.append(chain.ready())
        if self._left is not None:
            self._left -= len(claim.claimed)
        return out

    def lost(self, spec: EpisodeSpec, reason: str) -> None:
        chain = self._by_key.get(spec.key)
        later = 0 if chain is None else len(chain.specs) - chain.position - 1
        super().lost(spec, reason + (f"; the {later} later episodes of its chain wait for a rerun" if later else ""))
        if chain is not None:  # its later episodes need this one's evidence: the chain stops here, a rerun goes on
            chain.position = len(chain.specs)
            chain.in_flight = False

    def finished(self, spec: EpisodeSpec, record: dict[str, Any] | None = None) -> None:
        super().finished(spec, record)
        chain = self._by_key.get(spec.key)
        if chain is not None:
            chain.advance((record or {}).get("trajectory") or [])


def make_source(
    store: Store, experiment_id: str, specs: Sequence[EpisodeSpec], todo: Sequence[EpisodeSpec], *, limit: int | None = None,
    config_hash: str | None = None,
) -> LeaseSource:
    """The runner's source: a :class:`ChainLeaseSource` when the grid has chains, else a plain :class:`LeaseSource`
    (``config_hash``: it stores the finished records, :meth:`LeaseSource.finished`)."""
    if any(s.chain is not None for s in specs):
        return ChainLeaseSource(store, experiment_id, specs, todo, limit=limit, config_hash=config_hash)
    return LeaseSource(store, experiment_id, todo, limit=limit, config_hash=config_hash)
