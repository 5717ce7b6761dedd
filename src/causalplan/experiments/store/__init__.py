"""The results store: one row per episode, in SQLite by default or any SQLAlchemy database (PostgreSQL for shared use).

Tables
- ``migrations``: the names of the schema migrations applied, in order. Migrations are
  named, append-only functions (:data:`MIGRATIONS`); never edit one that has shipped, add
  the next instead.
- ``experiments``: one row per experiment id (the config's ``name``) with its config hash
  and the config itself. A store refuses a config whose hash differs from the stored one
  for the same id.
- ``episodes``: one row per episode, the store form of
  :class:`~causalplan.planners.record.EpisodeRecord` (:meth:`Store.records` reads them back as
  records) — experiment id, config hash, episode key, object, task, planner and label, fault, run
  index, seed, both rewards and percents, steps, the trajectory with each step's typed decision
  log (JSON), the initial belief and the causal model (JSON), LLM tokens, time spent, planner
  settings and provenance (package versions, git commit). ``(experiment_id, episode_key)`` is unique.

- ``episode_leases``: the episodes some run is playing now — experiment id, episode key, the
  owner (a token naming host and pid), its pid and host, when it claimed the episode and its
  last heartbeat, on the database's clock. A lease is taken before an episode is played and deleted
  with the claim after it is stored; one whose heartbeat is older than the stale time
  (``StoreOptions.lease_stale_s``), or whose owner is dead on this host, is stale and may be claimed
  again. So several runs (processes or machines) on one store share a grid, and none plays an episode
  another is playing or has stored.

- ``assist_sessions`` / ``assist_steps``: sessions of the assistant (``causalplan assist`` and
  ``serve``: a planner playing against a person, no hidden truth) and their answered steps, written
  as they happen (:mod:`causalplan.assist.store`); the report shows them as episodes of kind ``assist``.

- ``llm_spend`` / ``llm_plans``: every LLM request an experiment's runs paid for (tokens as the server
  reported them, USD at the run's prices; cache hits are not there), written by the process that paid, and
  the plans (``causalplan experiment plan``) its runs started from (:mod:`.spend`): what a budget counts and
  what ``status`` and the report show as spent.

- ``elicitations``: the causal models an LLM wrote for an ``llm:SPEC`` value of a grid's causal-model
  axis, one row per (experiment, object, task, spec, seed) — the model in the authors' line format
  and its attribute digest, the prompts, the raw answers, what parsing made of them, and edge
  metrics against the expert model (:mod:`causalplan.experiments.elicitations`). Written once, when
  the grid first expands; a resumed or concurrent run plans with the stored model.

Writes are transactional: a batch of finished episodes is committed together, with the release of their
leases (a run gathers them for ``StoreOptions.flush_s``, a few at least), so a killed run loses only the episodes
that were still in flight or finished within that time. A transient database fault (a lost
connection, a server restarting, a lock timeout…) is waited out: the operation is run again, whole,
within a budget (:mod:`.retry`; ``StoreOptions.retry_s``), and past it the run stops with one line.
Concurrent starts are safe: on SQLite
every write transaction takes the write lock first (``BEGIN IMMEDIATE``, with a busy
timeout), and migrations and registration re-check what is there inside it; on PostgreSQL
they hold a transaction-level advisory lock.

The package, by job: :mod:`.schema` (the tables), :mod:`.migrations` (append-only schema changes),
:mod:`.base` (opening a URL, write transactions, SQLite pragmas, migrating), :mod:`.episodes`
(experiments and episode I/O), :mod:`.leases` (claims and leases), :mod:`.elicitations` (the
elicited causal models), :mod:`.retry` (transient faults, the retry budget, the store's options);
the assistant's tables are read and written by :mod:`causalplan.assist.store`.
:class:`Store` is all of them in one object.
"""

from __future__ import annotations

from causalplan.experiments.store.base import NewerStoreError, ReadOnlyStoreError, StoreBase, now_iso, store_url
from causalplan.experiments.store.elicitations import ElicitationStore
from causalplan.experiments.store.episodes import EpisodeStore, StoredExperiment
from causalplan.experiments.store.leases import Claim, LeaseOwner, LeaseStore
from causalplan.experiments.store.migrations import MIGRATIONS
from causalplan.experiments.store.retry import StoreFullError, StoreOptions, StoreUnavailableError
from causalplan.experiments.store.schema import (
    ASSIST_SESSIONS,
    ASSIST_STEPS,
    ELICITATION_JSON_COLUMNS,
    ELICITATIONS,
    EPISODES,
    EXPERIMENTS,
    JSON_COLUMNS,
    LEASES,
    MIGRATIONS_TABLE,
    VOLATILE_COLUMNS,
    VOLATILE_LLM_KEYS,
    comparable,
    metadata,
)
from causalplan.experiments.store.spend import SpendStore


class Store(EpisodeStore, LeaseStore, ElicitationStore, SpendStore):
    """Open (creating and migrating as needed) the results store at a path or URL."""

    def __enter__(self) -> Store:
        return self


__all__ = [
    "ASSIST_SESSIONS",
    "ASSIST_STEPS",
    "ELICITATIONS",
    "ELICITATION_JSON_COLUMNS",
    "EPISODES",
    "EXPERIMENTS",
    "JSON_COLUMNS",
    "LEASES",
    "MIGRATIONS",
    "MIGRATIONS_TABLE",
    "VOLATILE_COLUMNS",
    "VOLATILE_LLM_KEYS",
    "Claim",
    "ElicitationStore",
    "EpisodeStore",
    "LeaseOwner",
    "LeaseStore",
    "NewerStoreError",
    "ReadOnlyStoreError",
    "SpendStore",
    "Store",
    "StoreBase",
    "StoreFullError",
    "StoreOptions",
    "StoreUnavailableError",
    "StoredExperiment",
    "comparable",
    "metadata",
    "now_iso",
    "store_url",
]
