"""The Ray executor: one Ray task per episode (``--executor ray``).

The cluster: ``address`` (``--ray-address``; ``auto`` is the last cluster ``ray start`` made on this
machine), else the usual Ray setting ``RAY_ADDRESS``, else a new local instance. Workers on other
machines need causalplan installed (or a ``runtime_env``). Planners and backends registered at run time (``register_planner``,
``register_backend``) go with every task, as they go to the local executor's worker processes.

An address that nothing answers at is one :class:`~causalplan.errors.ConfigError` line within
:data:`CONNECT_TIMEOUT_S` (``ray.init`` alone waits for minutes): a TCP connection to it is tried first,
and ``ray.init`` itself gets the rest of that time (with Ray's GCS connect timeout,
``RAY_gcs_rpc_server_connect_timeout_s``, raised past it unless it is set, so that Ray's own warnings
do not come before that line).

Faults. A task whose worker process crashed (``kill -9``, out of memory) or whose node was lost is
played again, up to ``retries`` times (the run option ``episode_retries``), each time after a longer wait
(:data:`RETRY_DELAY`); an episode is claimed and seeded, so a retry gives the same record. The executor
replays it itself (the tasks have Ray's ``max_retries=0``): Ray's own retries come at once, so a node that is
lost but not yet declared dead (Ray's health check takes up to a minute) could fail every try of its episodes within
seconds (a lost node once made 190 episodes fail that way at once). An episode waiting for its replay holds its
place among those in flight, so a lost node does not let the rest of the grid be sent after it. A node cut off
from the network (its processes alive) is declared dead by Ray, but its tasks never fail: once a node is declared
dead, a task that was in flight then and has not come back within :data:`DEAD_NODE_GRACE_S` is cancelled and
played again the same way (:class:`_NodeWatch`). One that still fails is *lost*: the source is told
(:meth:`~causalplan.experiments.executors.SpecSource.lost`; the runner records it in the store and reports
it at the end) and the rest of the grid is played. An error the episode itself raised (a planner's bug, a
backend that gave up) is not retried: it stops the run as with the local executor
(:class:`~causalplan.experiments.executors.EpisodeError`).
"""

from __future__ import annotations

import contextlib
import heapq
import logging
import os
import socket
import threading
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import Any

from causalplan.errors import ConfigError, plural
from causalplan.experiments.episode import play_spec
from causalplan.experiments.executor_base import POLL_S, EpisodeError, Result, SpecSource, as_source
from causalplan.experiments.grid import EpisodeSpec
from causalplan.planners.registry import Registrations, install_registrations, runtime_registrations
from causalplan.run_options import DEFAULT_RUN_OPTIONS

#: Seconds within which a Ray address that does not answer is an error.
CONNECT_TIMEOUT_S = 15.0
#: Seconds the TCP check of an address may take (of :data:`CONNECT_TIMEOUT_S`).
PROBE_TIMEOUT_S = 5.0

log = logging.getLogger("causalplan.experiments")


@dataclass(frozen=True)
class RetryDelay:
    """How long an episode whose worker or node died waits before it is played again: ``first_s`` before
    the first replay, ``factor`` times longer before each next one, never more than ``max_s``."""

    first_s: float
    factor: float
    max_s: float

    def before(self, replay: int) -> float:
        """Seconds before replay number ``replay`` (1 is the first)."""
        return min(self.max_s, self.first_s * self.factor ** (replay - 1))


#: The wait before each replay of an episode whose worker process or node died: 5 s, then 10, 20, 40, at
#: most 60. With the default two replays an episode's last try comes 15 s after its first failed; Ray may take up
#: to about a minute to declare a silent node dead (its health check: 5 misses 3 s apart, each after a 10 s timeout)
#: and stop sending work there: more replays (``--episode-retries 4``: the last 75 s after) outlast it.
RETRY_DELAY = RetryDelay(first_s=5.0, factor=2.0, max_s=60.0)

#: Seconds between two looks at the cluster's nodes (``ray.nodes()``, one call to the GCS) during a run.
NODE_CHECK_S = 5.0
#: Seconds a task in flight when a node was declared dead has to come back before it is taken for one of that
#: node's, cancelled and played again (:class:`_NodeWatch`). Ray fails the tasks of a node that died (its
#: processes gone) at once; a node cut off from the network, its processes alive, is declared dead by Ray's health
#: check (about a minute with Ray's defaults), but the tasks it held never fail: the driver waits for their
#: answer (seen with Ray 2.61 over a veth link taken down; the run had not ended 80 s after the node was declared
#: dead). Ray does not tell which node runs a task without its state API (the dashboard), so every task in flight
#: then gets this long, and those of live nodes that take longer are played again too (same seed, same record).
DEAD_NODE_GRACE_S = 30.0


class _NodeWatch:
    """The cluster's nodes declared dead during a run (:data:`NODE_CHECK_S`, :data:`DEAD_NODE_GRACE_S`)."""

    def __init__(self, ray: Any):
        self.ray = ray
        self.dead: set[str] = set(self._dead())
        self._next = time.monotonic() + NODE_CHECK_S

    def _dead(self) -> dict[str, str]:
        """The dead nodes' ids and addresses (none when the GCS cannot be asked: looked at again later)."""
        try:
            nodes = self.ray.nodes()
        except Exception as exc:  # a GCS that is away: nothing new is known
            log.debug("ray.nodes() failed: %s: %s", type(exc).__name__, exc)
            return {}
        return {str(n.get("NodeID")): str(n.get("NodeManagerAddress", "?")) for n in nodes if not n.get("Alive", True)}

    def newly_dead(self, now: float) -> list[str]:
        """The addresses of the nodes declared dead since the last look (at most one look per NODE_CHECK_S)."""
        if now < self._next:
            return []
        self._next = now + NODE_CHECK_S
        dead = self._dead()
        new = [address for node, address in dead.items() if node not in self.dead]
        self.dead |= dead.keys()
        return new


def _play_registered(spec: EpisodeSpec, registrations: Registrations | None) -> dict[str, Any]:
    """A Ray task: repeat the driver's run-time registrations in this worker (Ray workers are
    separate processes that rebuild the registry from entry points only), then play ``spec``."""
    if registrations is not None:
        install_registrations(registrations)
    return play_spec(spec)


def probe_address(address: str, timeout_s: float = PROBE_TIMEOUT_S) -> None:
    """Raise a one-line ConfigError unless something accepts a TCP connection at ``address``
    (``HOST:PORT``, the head's GCS port, or ``ray://HOST:PORT``, Ray Client); ``auto`` and ``local`` pass."""
    if address in ("auto", "local"):
        return
    host, sep, port = address.removeprefix("ray://").rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise ConfigError(
            f"--ray-address {address}: must be HOST:PORT (the head's GCS port, 6379 unless `ray start --port` "
            "says otherwise), ray://HOST:PORT (Ray Client), or auto"
        )
    try:
        with socket.create_connection((host.strip("[]"), int(port)), timeout=timeout_s):
            pass
    except OSError as exc:
        reason = "no answer" if isinstance(exc, TimeoutError) else exc.strerror or str(exc)
        raise ConfigError(
            f"--ray-address {address}: no Ray cluster answers there ({reason}); start one with "
            "`ray start --head` or give its head's address"
        ) from None


def _init_within(ray: Any, target: str | None, timeout_s: float) -> None:
    """``ray.init``, given up (a ConfigError) when it has not connected within ``timeout_s``."""
    # no address: a new local instance ("local"; None would join the last `ray start` cluster of this machine)
    extra: dict[str, Any] = {} if target else {"include_dashboard": False}
    outcome: list[BaseException | None] = []

    def init() -> None:
        try:
            ray.init(address=target or "local", logging_level=logging.WARNING, **extra)
            outcome.append(None)
        except BaseException as exc:  # handed to the caller's thread
            outcome.append(exc)

    if target is None:  # a local instance: nothing to wait for on the network
        init()
    else:
        quiet = _NotMainThreadFilter()  # Ray warns that it sets no SIGTERM handler from a thread: the CLI has its own
        logging.getLogger("ray").addFilter(quiet)
        for handler in logging.getLogger("ray").handlers:
            handler.addFilter(quiet)
        thread = threading.Thread(target=init, name="causalplan-ray-init", daemon=True)
        thread.start()
        thread.join(timeout_s)
    where = target or "local"
    if not outcome:
        raise ConfigError(f"--ray-address {where}: no Ray cluster answered within {timeout_s:.0f} s")
    error = outcome[0]
    if isinstance(error, (ConnectionError, ValueError, RuntimeError)):
        raise ConfigError(f"cannot start or reach Ray (address {where}): {str(error).splitlines()[0]}") from None
    if error is not None:
        raise error


class _NotMainThreadFilter(logging.Filter):
    def filter(self, record: logging.LogRecord) -> bool:
        return "not the main thread" not in record.getMessage()


class RayExecutor:
    """One Ray task per episode, at most ``2 × cluster CPUs`` in flight (see the module docstring)."""

    def __init__(
        self, workers: int | None = None, address: str | None = None, *,
        retries: int = DEFAULT_RUN_OPTIONS.episode_retries,
    ):
        target = address or os.environ.get("RAY_ADDRESS") or None
        if target is not None:
            # Ray's core warns on stderr when the GCS has not answered within 5 s: with a longer connect timeout
            # (unless one is set; Ray reads it when imported) it stays quiet until this run gave up with its line
            os.environ.setdefault("RAY_gcs_rpc_server_connect_timeout_s", str(int(4 * CONNECT_TIMEOUT_S)))
        try:
            import ray
        except ImportError:
            raise ConfigError("the Ray executor needs ray: pip install 'causalplan[ray]'") from None
        self.ray = ray
        self._started = False
        if not ray.is_initialized():
            started = time.monotonic()
            if target is not None:
                probe_address(target)
            _init_within(ray, target, max(1.0, CONNECT_TIMEOUT_S - (time.monotonic() - started)))
            self._started = True
        cpus = int(ray.cluster_resources().get("CPU", 1))
        self.in_flight = max(1, 2 * (workers or cpus))
        self.retries = retries
        # max_retries=0: this executor replays a task whose worker died or whose node was lost, after RETRY_DELAY
        self._remote = ray.remote(num_cpus=1, max_retries=0, retry_exceptions=False)(_play_registered)
        self._remote_io = ray.remote(num_cpus=0.25, max_retries=0, retry_exceptions=False)(_play_registered)
        # this process's run-time planner/backend registrations go with every task (one object in Ray's store)
        registrations = runtime_registrations()
        self._registrations: Any = ray.put(registrations) if any(registrations) else None

    def run(self, specs: Sequence[EpisodeSpec] | SpecSource) -> Iterator[Result]:
        ray = self.ray
        source = as_source(specs)
        pending: dict[Any, tuple[EpisodeSpec, int]] = {}  # a task in flight: its episode, the replays before it
        waiting: list[tuple[float, int, EpisodeSpec, int]] = []  # a heap of replays due: (when, order, episode, replay)
        suspects: dict[Any, tuple[float, str]] = {}  # in flight when a node was declared dead: (given up at, node)
        watch = _NodeWatch(ray)
        order = 0

        def replay_later(spec: EpisodeSpec, replay: int) -> None:
            nonlocal order
            order += 1
            heapq.heappush(waiting, (time.monotonic() + RETRY_DELAY.before(replay + 1), order, spec, replay + 1))

        try:
            while not source.exhausted or pending or waiting:
                now = time.monotonic()
                while waiting and waiting[0][0] <= now:
                    _, _, spec, replay = heapq.heappop(waiting)
                    pending[self._submit(spec)] = (spec, replay)
                room = self.in_flight - len(pending) - len(waiting)  # a replay due later keeps its place
                # claimed when half the places are free, not one episode per finished one (a claim is a round trip
                # to the store): the other half keeps every CPU busy meanwhile
                if room >= max(1, self.in_flight // 2) and not source.exhausted:
                    for spec in source.take(room):
                        pending[self._submit(spec)] = (spec, 0)
                if not pending:
                    if waiting:
                        time.sleep(max(0.0, waiting[0][0] - time.monotonic()))
                    else:
                        source.wait()
                    continue
                # never longer than a look at the nodes: a task of a node cut off never comes back on its own
                timeout = NODE_CHECK_S if source.exhausted else min(POLL_S, NODE_CHECK_S)
                for due in [w[0] for w in waiting[:1]] + [given_up for given_up, _ in suspects.values()]:
                    timeout = min(timeout, max(0.0, due - now))  # until the next replay or give-up is due
                done, _ = ray.wait(list(pending), num_returns=1, timeout=timeout)
                for ref in done:
                    spec, replay = pending.pop(ref)
                    suspects.pop(ref, None)
                    record = self._result(ref, spec, replay, source)
                    if record is None and replay < self.retries:  # died: played again after a longer wait
                        replay_later(spec, replay)
                    elif record is not None:
                        yield spec, record
                now = time.monotonic()
                for address in watch.newly_dead(now):
                    for ref in pending:
                        suspects.setdefault(ref, (now + DEAD_NODE_GRACE_S, address))
                for ref, (given_up, address) in list(suspects.items()):
                    if now < given_up:
                        continue
                    del suspects[ref]
                    spec, replay = pending.pop(ref)
                    with contextlib.suppress(Exception):  # the node may be out of reach: its task is dropped here
                        ray.cancel(ref, force=True)
                    reason = (f"NodeDiedError: node {address} was declared dead and this task, in flight then, did not "
                              f"come back within {DEAD_NODE_GRACE_S:.0f} s")
                    if self._died(spec, replay, reason, source):
                        replay_later(spec, replay)
        finally:
            for ref in pending:
                ray.cancel(ref, force=True)

    def _submit(self, spec: EpisodeSpec) -> Any:
        fn = self._remote_io if spec.concurrency == "thread" else self._remote
        return fn.remote(spec, self._registrations)

    def _result(self, ref: Any, spec: EpisodeSpec, replay: int, source: SpecSource) -> dict[str, Any] | None:
        """The task's record; None when its worker or node died (told to the source as lost on the last try)."""
        try:
            record: dict[str, Any] = self.ray.get(ref)
            return record
        except self.ray.exceptions.RayTaskError as exc:  # the episode raised: Ray wraps its exception
            raise EpisodeError(spec, getattr(exc, "cause", None) or exc) from exc
        except self.ray.exceptions.RayError as exc:  # a crashed worker, a lost node, a lost object
            first = (str(exc).strip().splitlines() or [""])[0]
            self._died(spec, replay, f"{type(exc).__name__}: {first}", source)
            return None

    def _died(self, spec: EpisodeSpec, replay: int, reason: str, source: SpecSource) -> bool:
        """An episode whose worker or node died: whether it is played again (said on stderr), else it is lost (told
        to the source)."""
        if replay < self.retries:
            log.warning("episode %s: its worker or node died (%s); played again in %.0f s (try %d of %d)",
                        spec.key, reason, RETRY_DELAY.before(replay + 1), replay + 2, self.retries + 1)
            return True
        source.lost(spec, f"{reason} (tried {plural(replay + 1, 'time')})")
        return False

    def close(self) -> None:
        if self._started:
            self.ray.shutdown()
            self._started = False
