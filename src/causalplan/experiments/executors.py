"""Executors: where episodes run. Episodes are independent, so any order gives the same store.

- :class:`LocalExecutor` — CPU-bound planners (reference, POMCP, an embedded LLM) in a pool of
  worker processes; LLM planners that call an HTTP endpoint in a bounded pool of threads, so
  several requests are in flight without flooding the endpoint (retries with backoff on
  rate limits live in the LLM backend wrapper). ``workers=1`` runs the CPU-bound ones in
  this process, which is easiest to debug. A worker process that
  dies (``kill -9``, the OOM killer) breaks its pool: the episodes the pool held are played
  again in a new one, each up to ``episode_retries`` times; one that is still lost is reported
  at the end and the rest of the grid is played (as with Ray).
- :class:`~causalplan.experiments.ray_executor.RayExecutor` — one Ray task per episode
  (``--executor ray``, ``--ray-address``); a crashed worker or a lost node is retried
  (:mod:`causalplan.experiments.ray_executor`).

Both yield ``(spec, record)`` pairs as episodes finish and keep only a bounded number of
episodes in flight, so stopping early wastes little work. They take the episodes from a list,
or pull them as they need them from a :class:`SpecSource` (the runner's claims on a shared
store: other runs may be playing the same grid). Fast episodes (reference planners)
go to worker processes in chunks of about 50 ms of work, to save round trips.

Worker processes exit when the process that started them dies, even by ``kill -9``: on Linux
they ask the kernel for SIGKILL when their parent exits (``PR_SET_PDEATHSIG``), and on every
platform a watchdog thread waits on the parent's sentinel and polls its pid. Once the workers
are gone the multiprocessing resource tracker sees its pipe close and exits too, so nothing
keeps the runner's stdout open.

Interrupts are the parent's business. A terminal's Ctrl-C goes to the whole process group, but
worker processes ignore SIGINT (they start with it blocked, so even one still importing does not
print a traceback, and their initializer ignores it), and the parent decides: its
KeyboardInterrupt stops the run. :meth:`LocalExecutor.close` never waits on a worker for long:
idle ones get ``GRACE_S`` to exit, busy ones (the run stopped early: their results are not
wanted) are terminated at once, then killed after ``KILL_AFTER_S``, so a run ends promptly and
nothing is left for the interpreter's exit to wait on. :func:`deferred_signals` holds SIGINT
and SIGTERM back while a step must not be cut short (starting a worker process, the runner's
cleanup).
"""

from __future__ import annotations

import concurrent.futures as cf
import multiprocessing
import os
import signal
import sys
import threading
import time
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures.process import BrokenProcessPool
from contextlib import contextmanager
from typing import Any

from causalplan.errors import ConfigError, plural
from causalplan.experiments.episode import play_spec
from causalplan.experiments.executor_base import (  # re-exported: the names runs and tests take from here
    POLL_S,
    EpisodeError,
    Executor,
    ListSource,
    Result,
    SpecSource,
    as_source,
)
from causalplan.experiments.grid import EpisodeSpec
from causalplan.planners.registry import REGISTRY, Registrations, install_registrations, runtime_registrations
from causalplan.plugins import load_factory

__all__ = ["POLL_S", "EpisodeError", "Executor", "ListSource", "LocalExecutor", "Result", "SpecSource", "as_source",
           "default_workers", "deferred_signals", "make_executor", "play_chunk"]


def default_workers() -> int:
    return max(1, os.cpu_count() or 1)


def play_chunk(specs: Sequence[EpisodeSpec]) -> list[dict[str, Any]]:
    """Several short episodes in one task (one round trip to a worker process)."""
    return [play_spec(s) for s in specs]


#: The signals :func:`deferred_signals` holds back.
DEFERRED_SIGNALS = (signal.SIGINT, signal.SIGTERM)


def _set_handler(signum: int, handler: Any) -> None:
    """``signal.signal``, sure to set the handler: it first runs the Python handlers of signals that are
    pending, and one of them may raise (KeyboardInterrupt) before the handler is set; then it is set
    all the same and the first such error raised."""
    error: BaseException | None = None
    while True:
        try:
            signal.signal(signum, handler)
            break
        except ValueError:  # not the main thread, or not a signal of this platform
            break
        except BaseException as exc:
            error = error or exc
    if error is not None:
        raise error


@contextmanager
def _python_handlers(handler: Callable[[int, Any], Any], previous: dict[int, Callable[[int, Any], Any]]) -> Iterator[None]:
    """``handler`` in place of the Python-level handler of each of :data:`DEFERRED_SIGNALS` that has one, during the
    block; ``previous`` is filled with the handlers replaced (each before its replacement is set) and they are put
    back after it. A signal left to its default action or ignored is not touched."""
    try:
        for signum in DEFERRED_SIGNALS:
            current = signal.getsignal(signum)
            if callable(current):
                previous[signum] = current
                _set_handler(signum, handler)
        yield
    finally:
        for held, replaced in previous.items():
            _set_handler(held, replaced)


@contextmanager
def deferred_signals(redeliver: bool = True) -> Iterator[None]:
    """Hold back SIGINT and SIGTERM during the block, so that it is not cut short (by a KeyboardInterrupt,
    say): one that arrives is noted, and after the block its handler runs (``redeliver``; not if the block
    raised: a signal then only adds to an error already on its way) or it is dropped.

    Only the Python-level handlers are swapped: in the main thread, for signals handled from Python
    (SIGINT's KeyboardInterrupt, a CLI's own handler). Elsewhere, and for a signal left to its default
    action or ignored, nothing changes."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    caught: list[tuple[int, Any]] = []
    previous: dict[int, Callable[[int, Any], Any]] = {}
    with _python_handlers(lambda signum, frame: caught.append((signum, frame)), previous):
        yield
    if redeliver:
        for arrived, frame in caught:
            if arrived in previous:
                previous[arrived](arrived, frame)


@contextmanager
def surfaced_signals() -> Iterator[None]:
    """Around code that may swallow the exception a signal's handler raises: numba's compiler calls Python from C
    through ctypes callbacks, and a KeyboardInterrupt raised in one is printed ("Exception ignored on calling
    ctypes callback function") and dropped, so a Ctrl-C while an episode loads its kernels was lost and the run
    went on to the end. When a SIGINT or SIGTERM handler raised during the block and the block ended without an
    exception, that exception is raised after it (and ctypes's report of dropping it is not printed: the run's
    own line says it stopped). In the main thread only (elsewhere nothing changes)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    raised: list[BaseException] = []
    previous: dict[int, Callable[[int, Any], Any]] = {}
    report = sys.unraisablehook

    def noted(signum: int, frame: Any) -> None:
        try:
            previous[signum](signum, frame)
        except BaseException as exc:
            raised.append(exc)
            raise

    def quiet(unraisable: Any) -> None:
        if not any(unraisable.exc_value is exc for exc in raised):
            report(unraisable)

    sys.unraisablehook = quiet
    try:
        with _python_handlers(noted, previous):
            yield
    finally:
        sys.unraisablehook = report
    if raised:
        raise raised[0]


@contextmanager
def _sigint_blocked() -> Iterator[None]:
    """Block SIGINT in this thread during the block: processes started in it inherit the blocked signal,
    so a Ctrl-C cannot interrupt them before their initializer ignores it (:func:`_worker_init`).
    A SIGINT that arrives meanwhile is delivered when the block ends (or to another thread)."""
    if not hasattr(signal, "pthread_sigmask"):
        yield
        return
    old = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


_PR_SET_PDEATHSIG = 1
_WATCHDOG_POLL_S = 1.0


def _worker_init(parent_pid: int, registrations: Registrations | None = None) -> None:
    """Initializer of the worker processes: ignore SIGINT (a terminal's Ctrl-C reaches the whole process
    group: the parent decides what it means), die with the parent (see the module docstring), and
    repeat the parent's run-time planner/backend registrations (a spawned worker rebuilds the registry)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if hasattr(signal, "pthread_sigmask"):  # started with SIGINT blocked (_sigint_blocked): a pending one is dropped
        signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})
    if registrations is not None:
        install_registrations(registrations)
    if sys.platform.startswith("linux"):
        try:
            import ctypes

            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(_PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0)
        except (OSError, AttributeError):  # no prctl: the watchdog below still works
            pass
    # the parent may have died before the death signal was set: then we are already orphaned
    if os.getppid() != parent_pid:
        os._exit(1)
    threading.Thread(target=_watch_parent, args=(parent_pid,), name="causalplan-parent-watchdog", daemon=True).start()


def _watch_parent(parent_pid: int) -> None:
    """Exit this worker as soon as its parent is gone (its sentinel closes, or we are re-parented)."""
    from multiprocessing.connection import wait

    parent = multiprocessing.parent_process()
    sentinel = getattr(parent, "sentinel", None)
    while True:
        if sentinel is not None:
            try:
                if wait([sentinel], timeout=_WATCHDOG_POLL_S):
                    os._exit(1)
            except OSError:
                sentinel = None
        else:
            threading.Event().wait(_WATCHDOG_POLL_S)
        if os.name == "posix" and os.getppid() != parent_pid:
            os._exit(1)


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


class _Schedule:
    """The local executor's queues: specs pulled from the source as slots free up, queued per planner
    label (source order within a label) and taken round-robin across labels; a future runs a chunk of one
    label's episodes, sized from that label's mean episode time (one for threads and for slow planners).
    Enough is pulled to fill every free slot with a full chunk. Once the source has nothing more to give,
    the episodes left are shared out: a chunk is at most a worker's share of its label's queue, so that
    the last episodes of a grid do not wait in one worker's chunk while the others are idle.

    While the worker processes start (``starting``: until the first chunk comes back; a second or so of imports
    and cached kernels each), this process plays episodes of its own, one at a time, from a claim of its own:
    a grid shorter than a worker's start is not slower with workers than without, and a longer one gains that
    second (the records are the same whoever plays an episode: each has its own seed)."""

    def __init__(self, workers: int, llm_concurrency: int, make_pool: Callable[[str], cf.Executor]):
        self.inline = workers == 1
        self.workers = workers
        self.draining = False  # the source is exhausted: what is queued is all there is
        self.warmed: set[str] = set()  # planners whose warm hook has run
        self.queues: dict[str, deque[EpisodeSpec]] = {}
        self.kind_of: dict[str, str] = {}  # label -> process | thread
        self.chunks: dict[str, _ChunkSize] = {}
        self.pools: dict[str, cf.Executor] = {}
        self.limits = {"process": 2 * workers, "thread": llm_concurrency}
        self.in_flight = {"process": 0, "thread": 0}
        self.tries: dict[str, int] = {}  # episode key -> times its process pool broke under it (this run)
        self._make_pool = make_pool
        self._turn = 0
        self.shared = False  # another run plays the same grid (the source says so at each refill)
        self.starting = workers > 1  # the worker processes are not up yet: this process plays meanwhile

    def queued(self) -> int:
        return sum(len(q) for q in self.queues.values())

    def chunk_of(self, label: str) -> int:
        """Episodes of the label a future runs."""
        return self.chunks[label]() if self.kind_of.get(label, "process") == "process" and label in self.chunks else 1

    #: Seconds of work the episodes queued for a worker process may hold at most when claimed: an episode of a
    #: second is claimed a few at a time for each slot (fewer claims on the store), one of a minute one per slot
    CLAIM_S = 4.0

    def claim_of(self, label: str) -> int:
        """Episodes of the label claimed for one slot: a chunk, or as many as take about :attr:`CLAIM_S` (process
        labels whose episode time is known; threads, labels not seen yet, and a grid another run is playing too —
        :attr:`shared` — a chunk: two runs share a label's episodes instead of one claiming seconds of them)."""
        chunk = self.chunk_of(label)
        mean_s = self.chunks[label].mean_s if label in self.chunks else None
        if self.kind_of.get(label, "process") != "process" or mean_s is None or self.shared:
            return chunk
        return max(chunk, min(_ChunkSize.MAX, int(self.CLAIM_S / max(mean_s, 1e-6))))

    def quota(self, label: str) -> int:
        """A full claim (:meth:`claim_of`) for every slot of the label's kind (this process too while the workers
        start), less those queued: fast labels claim in big batches, slow ones (and labels not seen yet) one per
        slot, so runs sharing a store share them too."""
        return max(0, self.slots(self.kind_of.get(label, "process")) * self.claim_of(label)
                   - len(self.queues.get(label, ())))

    def slots(self, kind: str) -> int:
        """Claims of the kind (process or thread) held at once: one per place in flight, and one for this process
        while the worker processes start (it plays meanwhile)."""
        return self.limits[kind] + (1 if kind == "process" and self.starting else 0)

    def refill(self, source: SpecSource) -> None:
        self.shared = source.shared  # another live run holds or stored episodes of the grid
        if source.exhausted:
            self.draining = True
            return
        total = sum(  # in all, a full claim of the kind's fastest label for every slot (and this process, starting)
            self.slots(kind) * max([self.claim_of(label) for label in self.queues if self.kind_of[label] == kind] or [1])
            for kind in (set(self.kind_of.values()) or {"process"})
        )
        have = self.queued()
        if 2 * have > total:
            return
        for spec in source.take(total - have, self.quota):
            if spec.planner_label not in self.queues:
                self._new_label(spec)
            self.queues[spec.planner_label].append(spec)
        self.draining = source.exhausted

    def _new_label(self, spec: EpisodeSpec) -> None:
        label = spec.planner_label
        self.queues[label] = deque()
        kind = self.kind_of[label] = "thread" if spec.concurrency == "thread" else "process"
        self.chunks[label] = _ChunkSize()
        if kind == "process" and not self.inline:
            self._warm(spec.planner)
        if kind not in self.pools and not (kind == "process" and self.inline):
            self.pools[kind] = self._make_pool(kind)

    def _warm(self, planner: str) -> None:
        """The planner's ``warm`` hook, once, here, before worker processes play it (a compile cache filled
        once instead of by every worker at the same time)."""
        if planner in self.warmed:
            return
        self.warmed.add(planner)
        info = REGISTRY.get(planner)
        if info is not None and info.warm is not None:
            with surfaced_signals():  # numba compiles: a Ctrl-C meanwhile is not lost
                load_factory(info.warm, info.owner)()

    def next_label(self, kind: str) -> str | None:
        labels = [label for label, q in self.queues.items() if q and self.kind_of[label] == kind]
        if not labels:
            return None
        self._turn += 1
        return labels[self._turn % len(labels)]

    def batches(self) -> Iterator[tuple[cf.Executor, list[EpisodeSpec]]]:
        """The chunks to submit now, one per free slot of each pool."""
        for kind, pool in self.pools.items():
            while self.in_flight[kind] < self.limits[kind] and (label := self.next_label(kind)) is not None:
                queue = self.queues[label]
                size = 1 if kind != "process" else self.chunks[label]()
                if self.draining and size > 1:  # the end of the grid: a worker's share at most
                    size = min(size, -(-len(queue) // self.workers))
                self.in_flight[kind] += 1
                yield pool, [queue.popleft() for _ in range(min(size, len(queue)))]

    def inline_left(self) -> bool:
        """Whether this process has episodes of its own to play (workers=1, or the workers are starting)."""
        return (self.inline or self.starting) and any(
            q and self.kind_of[label] == "process" for label, q in self.queues.items())

    def done(self, spec: EpisodeSpec, record: dict[str, Any]) -> None:
        self.chunks[spec.planner_label].update(float(record["elapsed_s"]))


def _play_inline(plan: _Schedule) -> Result:
    """The next CPU-bound episode, played in this process (``workers=1``, or while the workers start)."""
    label = plan.next_label("process")
    assert label is not None
    spec = plan.queues[label].popleft()
    try:
        with surfaced_signals():  # a first episode loads numba's kernels: a Ctrl-C meanwhile is not lost
            record = play_spec(spec)
    except Exception as exc:
        raise EpisodeError(spec, exc) from exc
    plan.done(spec, record)
    return spec, record


class LocalExecutor:
    #: Seconds :meth:`close` gives idle worker processes to exit on their own before terminating them.
    GRACE_S = 3.0
    #: Seconds it gives a terminated worker process before killing it (and a killed one to be reaped).
    KILL_AFTER_S = 1.0

    def __init__(self, workers: int | None = None, llm_concurrency: int = 4, retries: int | None = None):
        from causalplan.run_options import DEFAULT_RUN_OPTIONS

        self.workers = max(1, workers or default_workers())
        self.llm_concurrency = max(1, llm_concurrency)
        # a worker process that dies (kill -9, the OOM killer) breaks its pool: the episodes it held are
        # played again in a new pool, each up to ``retries`` times (the run option episode_retries)
        self.retries = DEFAULT_RUN_OPTIONS.episode_retries if retries is None else retries
        self._pools: list[cf.Executor] = []
        self._futures: dict[cf.Future[list[dict[str, Any]]], cf.Executor] = {}  # submitted, not yet collected

    def _submit(self, pool: cf.Executor, batch: list[EpisodeSpec]) -> cf.Future[list[dict[str, Any]]]:
        if isinstance(pool, cf.ProcessPoolExecutor):
            # a submit may start a worker process: not cut short by a KeyboardInterrupt half-way, and the
            # process starts with SIGINT blocked (its initializer then ignores it)
            with deferred_signals(), _sigint_blocked():
                fut = pool.submit(play_chunk, batch)
                self._futures[fut] = pool  # before a held-back interrupt is raised: close() sees it running
        else:
            fut = pool.submit(play_chunk, batch)
            self._futures[fut] = pool
        return fut

    def _pool(self, kind: str) -> cf.Executor:
        if kind == "thread":
            pool: cf.Executor = cf.ThreadPoolExecutor(self.llm_concurrency, thread_name_prefix="causalplan-llm-thread")
        else:
            # spawn, not fork: workers may start native threads (llama.cpp, numba) of their own.
            pool = cf.ProcessPoolExecutor(
                self.workers, mp_context=multiprocessing.get_context("spawn"),
                initializer=_worker_init, initargs=(os.getpid(), runtime_registrations()),
            )
        self._pools.append(pool)
        return pool

    def run(self, specs: Sequence[EpisodeSpec] | SpecSource) -> Iterator[Result]:
        source = as_source(specs)
        plan = _Schedule(self.workers, self.llm_concurrency, self._pool)
        pending: dict[cf.Future[list[dict[str, Any]]], list[EpisodeSpec]] = {}
        try:
            while True:
                plan.refill(source)
                for pool, batch in plan.batches():
                    pending[self._submit(pool, batch)] = batch
                inline_left = plan.inline_left()
                if pending:
                    # poll while this process has episodes of its own to play, or the source may have more later
                    timeout = 0 if inline_left else None if source.exhausted or plan.queued() else POLL_S
                    yield from self._collect(pending, plan, timeout, source)
                if inline_left:
                    yield _play_inline(plan)
                elif not pending and not plan.queued():
                    if source.exhausted:
                        return
                    source.wait()
        finally:
            for fut in pending:
                fut.cancel()

    def _collect(
        self, pending: dict[cf.Future[list[dict[str, Any]]], list[EpisodeSpec]], plan: _Schedule, timeout: float | None,
        source: SpecSource,
    ) -> Iterator[Result]:
        """The episodes of the futures that finish within ``timeout`` (at least one when it is None)."""
        done, _ = cf.wait(pending, timeout=timeout, return_when=cf.FIRST_COMPLETED)
        for fut in done:
            batch = pending.pop(fut)
            pool = self._futures.pop(fut, None)
            kind = plan.kind_of[batch[0].planner_label]
            plan.in_flight[kind] -= 1
            if kind == "process":
                plan.starting = False  # a worker process is up: this process only schedules from now on
            try:
                records = fut.result()
            except BrokenProcessPool as exc:
                self._broken(plan, kind, pool, batch, source, exc)
                continue
            except Exception as exc:
                raise EpisodeError(batch[0] if len(batch) == 1 else _first_failing(batch), exc) from exc
            for spec, record in zip(batch, records, strict=True):
                plan.done(spec, record)
                yield spec, record

    def _broken(self, plan: _Schedule, kind: str, pool: cf.Executor | None, batch: list[EpisodeSpec],
                source: SpecSource, exc: BaseException) -> None:
        """A worker process died: which episode it played is not known, so every episode of the broken
        pool goes back to the front of its queue for a new pool, or, past ``retries`` breaks, is lost
        (the source lists it; the rest of the grid goes on)."""
        if pool is not None and plan.pools.get(kind) is pool:
            plan.pools[kind] = self._pool(kind)  # the broken one is shut down with the others by close()
        for spec in reversed(batch):
            tries = plan.tries[spec.key] = plan.tries.get(spec.key, 0) + 1
            if tries <= self.retries:
                plan.queues[spec.planner_label].appendleft(spec)
            else:
                source.lost(spec, f"BrokenProcessPool: a worker process died while this episode was in its pool "
                                  f"({exc}; tried {plural(tries, 'time')})")

    def close(self) -> None:
        """Shut the pools down, never waiting long on a worker process (see the module docstring): after a
        finished run they are idle and exit at once; after a run stopped early (an error, an interrupt) the
        episodes still running are not wanted, and their workers are terminated. Episodes running in
        threads (HTTP LLM planners) cannot be stopped: a busy thread pool is not waited on
        (queued episodes are cancelled; the running ones end on their own)."""
        pools, self._pools = self._pools, []
        busy = {pool for fut, pool in self._futures.items() if not fut.done()}
        self._futures.clear()
        for pool in pools:
            if isinstance(pool, cf.ProcessPoolExecutor):
                _stop_process_pool(pool, 0.0 if pool in busy else self.GRACE_S, self.KILL_AFTER_S)
            else:
                pool.shutdown(wait=pool not in busy, cancel_futures=True)


def _stop_process_pool(pool: cf.ProcessPoolExecutor, grace_s: float, kill_after_s: float) -> None:
    """Shut ``pool`` down within about ``grace_s + 4 × kill_after_s``: its workers get ``grace_s`` to exit
    on their own (an idle one does as soon as it reads the shutdown sentinel), then are terminated
    (SIGTERM) and, ``kill_after_s`` later, killed; then the pool's manager thread, with no worker left to
    wait on, is joined (the interpreter's exit joins it too, without a timeout: it must not be left waiting)."""
    # CPython's ProcessPoolExecutor internals (the same from 3.9 to 3.13), noted before shutdown() drops
    # them: the workers (pid → Process; the manager thread forgets them as they exit), the manager
    # thread, and the queue the workers send their results on
    processes = list((getattr(pool, "_processes", None) or {}).values())
    manager = getattr(pool, "_executor_manager_thread", None)
    results = getattr(pool, "_result_queue", None)
    pool.shutdown(wait=False, cancel_futures=True)
    deadline = time.monotonic() + grace_s
    for p in processes:
        p.join(max(0.0, deadline - time.monotonic()))
    for stop in ("terminate", "kill"):
        alive = [p for p in processes if p.is_alive()]
        if not alive:
            break
        for p in alive:
            try:
                getattr(p, stop)()
            except (OSError, ValueError):  # already reaped, or closed
                pass
        deadline = time.monotonic() + kill_after_s
        for p in alive:
            p.join(max(0.0, deadline - time.monotonic()))
    if isinstance(manager, threading.Thread) and manager.is_alive():
        manager.join(kill_after_s)  # no worker left: it sees them gone and ends...
        writer = getattr(results, "_writer", None)
        if manager.is_alive() and writer is not None and not any(p.is_alive() for p in processes):
            # ...unless a worker was killed half-way through sending a result: the manager then waits for
            # the rest of the message, until the pipe's last writer (this process's end) is closed
            writer.close()
            manager.join(kill_after_s)


def _first_failing(batch: Sequence[EpisodeSpec]) -> EpisodeSpec:
    """Which episode of a failed chunk raised (replayed here; the others' results are discarded)."""
    for spec in batch:
        try:
            play_spec(spec)
        except Exception:
            return spec
    return batch[0]


def make_executor(
    kind: str, workers: int | None = None, llm_concurrency: int = 4, *, ray_address: str | None = None,
    retries: int | None = None,
) -> Executor:
    """The executor ``kind`` names (``local`` or ``ray``). ``ray_address``: the Ray cluster to join (else
    ``RAY_ADDRESS``, else a local instance); ``retries``: the run option ``episode_retries``."""
    if kind == "local":
        return LocalExecutor(workers, llm_concurrency, retries)
    if kind == "ray":
        from causalplan.experiments.ray_executor import RayExecutor
        from causalplan.run_options import DEFAULT_RUN_OPTIONS

        return RayExecutor(workers, ray_address, retries=DEFAULT_RUN_OPTIONS.episode_retries if retries is None else retries)
    raise ConfigError(f"unknown executor {kind!r}; use 'local' or 'ray'")
