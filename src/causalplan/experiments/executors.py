"""Executors: where episodes run. Episodes are independent, so any order gives the same store.

- :class:`LocalExecutor` — CPU-bound planners (reference, POMCP, an embedded LLM) in a pool of
  worker processes; LLM planners that call an HTTP endpoint in a bounded pool of threads, so
  several requests are in flight without flooding the endpoint (retries with backoff on
  rate limits live in the LLM backend wrapper). ``workers=1`` runs the CPU-bound ones in
  this process, which is easiest to debug. Embedded-model planners whose backend batches
  (``batch: true``) run in threads of this process too, as many as the model decodes at once
  (``parallel``), so one model serves them all (:func:`batched_slots`).
- :class:`RayExecutor` — one Ray task per episode (``--executor ray``); the cluster address
  comes from the usual Ray setting (``RAY_ADDRESS``), else ``ray.init()`` starts a local
  instance. Workers on other machines need causalplan installed (or a ``runtime_env``). Planners
  and backends registered at run time (``register_planner``, ``register_backend``) go with every
  task, as they go to the local executor's worker processes.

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
import logging
import multiprocessing
import os
import signal
import sys
import threading
import time
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from typing import Any, Protocol, runtime_checkable

from causalplan.errors import CausalplanError, ConfigError
from causalplan.experiments.episode import play_spec
from causalplan.experiments.grid import EpisodeSpec
from causalplan.planners.registry import Registrations, install_registrations, runtime_registrations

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


@runtime_checkable
class SpecSource(Protocol):
    """Episodes handed out as an executor asks for them."""

    def take(self, n: int, quota: Callable[[str], int] | None = None) -> list[EpisodeSpec]:
        """Up to ``n`` episodes to play now, at most ``quota(label)`` of each planner label (a source
        that no other run shares may ignore it); [] if none is available now (more may come later)."""
        ...

    @property
    def exhausted(self) -> bool:
        """True when no episode will come any more."""
        ...

    def wait(self) -> None:
        """Block a little while when nothing is available and nothing is in flight."""
        ...


class ListSource:
    """The episodes of a list, in order."""

    def __init__(self, specs: Sequence[EpisodeSpec]):
        self._specs = deque(specs)

    def take(self, n: int, quota: Callable[[str], int] | None = None) -> list[EpisodeSpec]:
        # no other run takes from a list: its order is kept, the quota is not needed
        return [self._specs.popleft() for _ in range(min(n, len(self._specs)))]

    @property
    def exhausted(self) -> bool:
        return not self._specs

    def wait(self) -> None:
        pass


def as_source(specs: Sequence[EpisodeSpec] | SpecSource) -> SpecSource:
    return specs if isinstance(specs, SpecSource) else ListSource(specs)


#: How long executors wait before asking a source that had nothing again.
POLL_S = 0.5


class Executor(Protocol):
    def run(self, specs: Sequence[EpisodeSpec] | SpecSource) -> Iterator[Result]:
        """Play the episodes, yielding each as it finishes (in any order)."""
        ...

    def close(self) -> None: ...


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

    def note(signum: int, frame: Any) -> None:
        caught.append((signum, frame))

    previous: dict[int, Callable[[int, Any], Any]] = {}
    try:
        for signum in DEFERRED_SIGNALS:
            handler = signal.getsignal(signum)
            if callable(handler):
                previous[signum] = handler
                _set_handler(signum, note)
        yield
    finally:
        for held, handler in previous.items():
            _set_handler(held, handler)
    if redeliver:
        for arrived, frame in caught:
            if arrived in previous:
                previous[arrived](arrived, frame)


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


class LocalExecutor:
    #: Seconds :meth:`close` gives idle worker processes to exit on their own before terminating them.
    GRACE_S = 3.0
    #: Seconds it gives a terminated worker process before killing it (and a killed one to be reaped).
    KILL_AFTER_S = 1.0

    def __init__(self, workers: int | None = None, llm_concurrency: int = 4):
        self.workers = max(1, workers or default_workers())
        self.llm_concurrency = max(1, llm_concurrency)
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

    def _pool(self, kind: str, size: int | None = None) -> cf.Executor:
        if kind in ("thread", "batch"):
            pool: cf.Executor = cf.ThreadPoolExecutor(size or self.llm_concurrency, thread_name_prefix=f"causalplan-llm-{kind}")
        else:
            # spawn, not fork: workers may start native threads (llama.cpp, numba) of their own.
            pool = cf.ProcessPoolExecutor(
                self.workers, mp_context=multiprocessing.get_context("spawn"),
                initializer=_worker_init, initargs=(os.getpid(), runtime_registrations()),
            )
        self._pools.append(pool)
        return pool

    def run(self, specs: Sequence[EpisodeSpec] | SpecSource) -> Iterator[Result]:
        # Specs are pulled from the source as slots free up, queued per planner label (source
        # order within a label) and taken round-robin across labels; a future runs a chunk of one
        # label's episodes, sized from that label's mean episode time (one for threads and for
        # slow planners). Enough is pulled to fill every free slot with a full chunk.
        source = as_source(specs)
        queues: dict[str, deque[EpisodeSpec]] = {}
        kind_of: dict[str, str] = {}
        chunks: dict[str, _ChunkSize] = {}
        inline = self.workers == 1
        pools: dict[str, cf.Executor] = {}
        limits = {"process": 2 * self.workers, "thread": self.llm_concurrency, "batch": 1}
        in_flight = {"process": 0, "thread": 0, "batch": 0}
        pending: dict[cf.Future[list[dict[str, Any]]], list[EpisodeSpec]] = {}
        turn = 0

        def queued() -> int:
            return sum(len(q) for q in queues.values())

        def chunk_of(label: str) -> int:  # episodes of the label a future runs
            return chunks[label]() if kind_of.get(label, "process") == "process" and label in chunks else 1

        def quota(label: str) -> int:
            # a full chunk for every slot of the label's kind, less those queued: fast labels claim in big
            # batches, slow ones (and labels not seen yet) one per slot, so runs sharing a store share them too
            return max(0, limits[kind_of.get(label, "process")] * chunk_of(label) - len(queues.get(label, ())))

        def refill() -> None:
            if source.exhausted:
                return
            total = sum(  # in all, a full chunk of the kind's fastest label for every slot
                limits[kind] * max([chunk_of(label) for label in queues if kind_of[label] == kind] or [1])
                for kind in (set(kind_of.values()) or {"process"})
            )
            have = queued()
            if 2 * have > total:
                return
            for spec in source.take(total - have, quota):
                label = spec.planner_label
                if label not in queues:
                    queues[label] = deque()
                    slots = batched_slots(spec)
                    kind_of[label] = "batch" if slots else "thread" if spec.concurrency == "thread" else "process"
                    chunks[label] = _ChunkSize()
                    kind = kind_of[label]
                    if slots:
                        limits["batch"] = max(limits["batch"], slots)
                    if kind not in pools and not (kind == "process" and inline):
                        pools[kind] = self._pool(kind, limits[kind] if kind == "batch" else None)
                queues[label].append(spec)

        def next_label(kind: str) -> str | None:
            nonlocal turn
            labels = [label for label, q in queues.items() if q and kind_of[label] == kind]
            if not labels:
                return None
            turn += 1
            return labels[turn % len(labels)]

        try:
            while True:
                refill()
                for kind, pool in pools.items():
                    while in_flight[kind] < limits[kind] and (label := next_label(kind)) is not None:
                        size = 1 if kind != "process" else chunks[label]()
                        batch = [queues[label].popleft() for _ in range(min(size, len(queues[label])))]
                        pending[self._submit(pool, batch)] = batch
                        in_flight[kind] += 1
                inline_left = inline and any(q and kind_of[label] == "process" for label, q in queues.items())
                if pending:
                    # poll while this process has episodes of its own to play (workers=1), or the
                    # source may have more later
                    timeout = 0 if inline_left else None if source.exhausted or queued() else POLL_S
                    done, _ = cf.wait(pending, timeout=timeout, return_when=cf.FIRST_COMPLETED)
                    for fut in done:
                        batch = pending.pop(fut)
                        self._futures.pop(fut, None)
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
                    chunks[label].update(float(record["elapsed_s"]))
                    yield spec, record
                elif not pending and not queued():
                    if source.exhausted:
                        return
                    source.wait()
        finally:
            for fut in pending:
                fut.cancel()

    def close(self) -> None:
        """Shut the pools down, never waiting long on a worker process (see the module docstring): after a
        finished run they are idle and exit at once; after a run stopped early (an error, an interrupt) the
        episodes still running are not wanted, and their workers are terminated. Episodes running in
        threads (HTTP or batched LLM planners) cannot be stopped: a busy thread pool is not waited on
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


def batched_slots(spec: EpisodeSpec) -> int | None:
    """Episodes of an embedded LLM planner whose backend batches (option ``batch``) all feed one
    model in this process, from threads: as many in flight as it decodes at once (``parallel``)."""
    if spec.concurrency != "thread" or not spec.options.get("batch"):
        return None
    from causalplan.llm.backends.embedded import default_parallel

    return int(spec.options.get("parallel") or default_parallel())


def _first_failing(batch: Sequence[EpisodeSpec]) -> EpisodeSpec:
    """Which episode of a failed chunk raised (replayed here; the others' results are discarded)."""
    for spec in batch:
        try:
            play_spec(spec)
        except Exception:
            return spec
    return batch[0]


def _play_registered(spec: EpisodeSpec, registrations: Registrations | None) -> dict[str, Any]:
    """A Ray task: repeat the driver's run-time registrations in this worker (Ray workers are
    separate processes that rebuild the registry from entry points only), then play ``spec``."""
    if registrations is not None:
        install_registrations(registrations)
    return play_spec(spec)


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
        self._remote = ray.remote(num_cpus=1, max_retries=0)(_play_registered)
        self._remote_io = ray.remote(num_cpus=0.25, max_retries=0)(_play_registered)
        # this process's run-time planner/backend registrations go with every task (one object in Ray's store)
        registrations = runtime_registrations()
        self._registrations: Any = ray.put(registrations) if any(registrations) else None

    def run(self, specs: Sequence[EpisodeSpec] | SpecSource) -> Iterator[Result]:
        ray = self.ray
        source = as_source(specs)
        pending: dict[Any, EpisodeSpec] = {}
        try:
            while not source.exhausted or pending:
                if len(pending) < self.in_flight and not source.exhausted:
                    for spec in source.take(self.in_flight - len(pending)):
                        fn = self._remote_io if spec.concurrency == "thread" else self._remote
                        pending[fn.remote(spec, self._registrations)] = spec
                if not pending:
                    source.wait()
                    continue
                done, _ = ray.wait(list(pending), num_returns=1, timeout=None if source.exhausted else POLL_S)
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
