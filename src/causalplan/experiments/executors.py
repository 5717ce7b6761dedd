"""Executors: where episodes run. Episodes are independent, so any order gives the same store.

- :class:`LocalExecutor` — CPU-bound planners (reference, POMCP, an embedded LLM) in a pool of
  worker processes; LLM planners that call an HTTP endpoint in a bounded pool of threads, so
  several requests are in flight without flooding the endpoint (retries with backoff on
  rate limits live in the LLM backend wrapper). ``workers=1`` runs the CPU-bound ones in
  this process, which is easiest to debug.
- :class:`RayExecutor` — one Ray task per episode (``--executor ray``); the cluster address
  comes from the usual Ray setting (``RAY_ADDRESS``), else ``ray.init()`` starts a local
  instance. Workers on other machines need causalplan installed (or a ``runtime_env``).

Both yield ``(spec, record)`` pairs as episodes finish and keep only a bounded number of
episodes in flight, so stopping early wastes little work. Fast episodes (reference planners)
go to worker processes in chunks of about 50 ms of work, to save round trips.
"""

from __future__ import annotations

import concurrent.futures as cf
import logging
import multiprocessing
import os
from collections import deque
from collections.abc import Iterator, Sequence
from typing import Any, Protocol

from causalplan.errors import CausalplanError, ConfigError
from causalplan.experiments.episode import play_spec
from causalplan.experiments.grid import EpisodeSpec

Result = tuple[EpisodeSpec, dict[str, Any]]


class EpisodeError(CausalplanError):
    """An episode raised; the run stops (finished episodes are kept and a rerun resumes)."""

    def __init__(self, spec: EpisodeSpec, error: BaseException):
        self.spec = spec
        self.error = error
        super().__init__(
            f"episode {spec.key} failed: {type(error).__name__}: {error} "
            "(the finished episodes are stored; rerun the same command to resume)"
        )


class Executor(Protocol):
    def run(self, specs: Sequence[EpisodeSpec]) -> Iterator[Result]:
        """Play the episodes, yielding each as it finishes (in any order)."""
        ...

    def close(self) -> None: ...


def default_workers() -> int:
    return max(1, os.cpu_count() or 1)


def play_chunk(specs: Sequence[EpisodeSpec]) -> list[dict[str, Any]]:
    """Several short episodes in one task (one round trip to a worker process)."""
    return [play_spec(s) for s in specs]


class _ChunkSize:
    """How many episodes to send a worker process at once: about TARGET_S of work, 1 for slow planners."""

    TARGET_S = 0.05
    MAX = 64

    def __init__(self) -> None:
        self.mean_s: float | None = None

    def update(self, elapsed_s: float) -> None:
        self.mean_s = elapsed_s if self.mean_s is None else 0.8 * self.mean_s + 0.2 * elapsed_s

    def __call__(self) -> int:
        if self.mean_s is None:
            return 1
        return max(1, min(self.MAX, int(self.TARGET_S / max(self.mean_s, 1e-6))))


class LocalExecutor:
    def __init__(self, workers: int | None = None, llm_concurrency: int = 4):
        self.workers = max(1, workers or default_workers())
        self.llm_concurrency = max(1, llm_concurrency)
        self._pools: list[cf.Executor] = []

    def _pool(self, kind: str) -> cf.Executor:
        if kind == "thread":
            pool: cf.Executor = cf.ThreadPoolExecutor(self.llm_concurrency, thread_name_prefix="causalplan-llm")
        else:
            # spawn, not fork: workers may start native threads (llama.cpp, numba) of their own.
            pool = cf.ProcessPoolExecutor(self.workers, mp_context=multiprocessing.get_context("spawn"))
        self._pools.append(pool)
        return pool

    def run(self, specs: Sequence[EpisodeSpec]) -> Iterator[Result]:
        # Specs are queued per planner label (grid order within a label) and taken round-robin
        # across labels; a future runs a chunk of one label's episodes, sized from that label's
        # mean episode time (one for threads and for slow planners).
        queues: dict[str, deque[EpisodeSpec]] = {}
        for spec in specs:
            queues.setdefault(spec.planner_label, deque()).append(spec)
        kind_of = {label: q[0].concurrency if q[0].concurrency == "thread" else "process" for label, q in queues.items()}
        inline = self.workers == 1
        pools: dict[str, cf.Executor] = {}
        if any(k == "process" for k in kind_of.values()) and not inline:
            pools["process"] = self._pool("process")
        if any(k == "thread" for k in kind_of.values()):
            pools["thread"] = self._pool("thread")
        limits = {"process": 2 * self.workers, "thread": self.llm_concurrency}
        chunks = {label: _ChunkSize() for label in queues}
        in_flight = {"process": 0, "thread": 0}
        pending: dict[cf.Future[list[dict[str, Any]]], list[EpisodeSpec]] = {}
        turn = 0

        def next_label(kind: str) -> str | None:
            nonlocal turn
            labels = [label for label, q in queues.items() if q and kind_of[label] == kind]
            if not labels:
                return None
            turn += 1
            return labels[turn % len(labels)]

        try:
            while True:
                for kind, pool in pools.items():
                    while in_flight[kind] < limits[kind] and (label := next_label(kind)) is not None:
                        size = 1 if kind == "thread" else chunks[label]()
                        batch = [queues[label].popleft() for _ in range(min(size, len(queues[label])))]
                        pending[pool.submit(play_chunk, batch)] = batch
                        in_flight[kind] += 1
                inline_left = inline and any(q and kind_of[label] == "process" for label, q in queues.items())
                if pending:
                    # poll while this process has episodes of its own to play (workers=1)
                    done, _ = cf.wait(pending, timeout=0 if inline_left else None, return_when=cf.FIRST_COMPLETED)
                    for fut in done:
                        batch = pending.pop(fut)
                        in_flight[kind_of[batch[0].planner_label]] -= 1
                        try:
                            records = fut.result()
                        except Exception as exc:
                            raise EpisodeError(batch[0] if len(batch) == 1 else _first_failing(batch), exc) from exc
                        for spec, record in zip(batch, records, strict=True):
                            chunks[spec.planner_label].update(float(record["elapsed_s"]))
                            yield spec, record
                if inline_left:
                    label = next_label("process")
                    assert label is not None
                    spec = queues[label].popleft()
                    try:
                        record = play_spec(spec)
                    except Exception as exc:
                        raise EpisodeError(spec, exc) from exc
                    yield spec, record
                elif not pending and not any(queues.values()):
                    return
        finally:
            for fut in pending:
                fut.cancel()

    def close(self) -> None:
        for pool in self._pools:
            pool.shutdown(wait=True, cancel_futures=True)
        self._pools.clear()


def _first_failing(batch: Sequence[EpisodeSpec]) -> EpisodeSpec:
    """Which episode of a failed chunk raised (replayed here; the others' results are discarded)."""
    for spec in batch:
        try:
            play_spec(spec)
        except Exception:
            return spec
    return batch[0]


class RayExecutor:
    """One Ray task per episode, at most ``2 × cluster CPUs`` in flight."""

    def __init__(self, workers: int | None = None, address: str | None = None):
        try:
            import ray
        except ImportError:
            raise ConfigError("the Ray executor needs ray: pip install 'causalplan[ray]'") from None
        self.ray = ray
        self._started = False
        if not ray.is_initialized():
            # an address (argument or RAY_ADDRESS) joins that cluster; none starts a local instance
            target = address or os.environ.get("RAY_ADDRESS") or None
            extra: dict[str, Any] = {} if target else {"include_dashboard": False}
            try:
                ray.init(address=target, logging_level=logging.WARNING, **extra)
            except (ConnectionError, ValueError, RuntimeError) as exc:
                raise ConfigError(f"cannot start or reach Ray (address {target or 'local'}): {exc}") from None
            self._started = True
        cpus = int(ray.cluster_resources().get("CPU", 1))
        self.in_flight = max(1, 2 * (workers or cpus))
        self._remote = ray.remote(num_cpus=1, max_retries=0)(play_spec)
        self._remote_io = ray.remote(num_cpus=0.25, max_retries=0)(play_spec)

    def run(self, specs: Sequence[EpisodeSpec]) -> Iterator[Result]:
        ray = self.ray
        pending: dict[Any, EpisodeSpec] = {}
        cursor = 0
        try:
            while cursor < len(specs) or pending:
                while cursor < len(specs) and len(pending) < self.in_flight:
                    spec = specs[cursor]
                    cursor += 1
                    fn = self._remote_io if spec.concurrency == "thread" else self._remote
                    pending[fn.remote(spec)] = spec
                done, _ = ray.wait(list(pending), num_returns=1)
                for ref in done:
                    spec = pending.pop(ref)
                    try:
                        record = ray.get(ref)
                    except Exception as exc:  # ray wraps the worker's exception
                        cause = getattr(exc, "cause", None) or exc
                        raise EpisodeError(spec, cause) from exc
                    yield spec, record
        finally:
            for ref in pending:
                ray.cancel(ref, force=True)

    def close(self) -> None:
        if self._started:
            self.ray.shutdown()
            self._started = False


def make_executor(kind: str, workers: int | None = None, llm_concurrency: int = 4) -> Executor:
    if kind == "local":
        return LocalExecutor(workers, llm_concurrency)
    if kind == "ray":
        return RayExecutor(workers)
    raise ConfigError(f"unknown executor {kind!r}; use 'local' or 'ray'")
