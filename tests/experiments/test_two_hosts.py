"""One study on two hosts, as docs/cluster.md describes it, with two network namespaces for the hosts.

Host A runs PostgreSQL (on its private address, port 5432, passwords checked), the Ray head (GCS on 6379,
dashboard off) and the driver, ``causalplan experiment run --executor ray``; host B runs a Ray worker node. The
password reaches the driver through a libpq password file (``PGPASSFILE``), never its command line; the Ray
token (Ray's token authentication) through ``RAY_AUTH_TOKEN_PATH``. Every server is checked to listen only on
its namespace's private address or loopback (``ss -ltnp`` inside each), and none of them in the machine's own
namespace. The grid's records equal a local run's; then host B is killed mid-run (every process of its node: a
private process namespace) and its episodes are played again on host A after a growing wait, and the run ends
with the whole grid stored, equal to the local run; and the same when host B is cut off from the network mid-run
(its end of the veth pair down, its processes alive), which Ray declares dead but whose tasks never fail.

Everything started here is stopped, and the namespaces and the veth pair removed, however the tests end.
"""

from __future__ import annotations

import contextlib
import re
import secrets
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest
from experiment_helpers import first_difference, run_and_kill, snapshot, stored_count, write_config
from netns_helpers import Host, addresses, listening, network, two_hosts, why_not
from ray_helpers import cli, env

from causalplan.experiments import load_config, run_experiment
from causalplan.experiments.ray_executor import DEAD_NODE_GRACE_S, RETRY_DELAY
from pg_helpers import PgServer, find_server

pytestmark = pytest.mark.slow

pytest.importorskip("ray", reason="the two-host test needs ray (pip install 'causalplan[ray]')")
psutil = pytest.importorskip("psutil")

#: Ports on host A, as in docs/cluster.md.
GCS_PORT, PG_PORT = 6379, 5432
#: Ray's other ports on every node, fixed as docs/cluster.md says so that a firewall can open exactly these.
NODE_PORTS = {"--node-manager-port": 6380, "--object-manager-port": 6381, "--runtime-env-agent-port": 6382,
              "--dashboard-agent-grpc-port": 6383, "--dashboard-agent-listen-port": 6384, "--metrics-export-port": 6385}
#: The ports of the worker processes (and the driver) of a node: one each.
WORKER_PORTS = range(10002, 10100)
#: Seconds a Ray node may take to start: it tells a hang from a slow machine, never a speed.
START_TIMEOUT_S = 180
#: Ray's health check of the nodes, quicker than its defaults (a node silent for about a minute is declared dead):
#: a node cut off from the network is declared dead within a few seconds (docs/cluster.md gives the settings).
HEALTH_CHECK = {"RAY_health_check_period_ms": "1000", "RAY_health_check_timeout_ms": "1000",
                "RAY_health_check_failure_threshold": "3"}
#: POMCP episodes long enough (a few tenths of a second) that host B dies while it plays one.
PLANNERS = [{"name": "pomcp+hcm", "options": {"simulations": 500}}, {"name": "greedy"}]


def _grid(path: Path) -> Path:
    return write_config(path, name="two-hosts", objects=["wall_lamp", "flashlight"], tasks=["troubleshooting"],
                        planners=PLANNERS, runs=2, seed=7)


@dataclass
class Cluster:
    a: Host
    b: Host
    pg: PgServer
    root: Path
    env: dict[str, str]
    head: subprocess.Popen[bytes]
    local: list[dict[str, Any]]  # the grid played by a local run

    def store_url(self) -> str:
        """A new database on host A's server, as host A's driver reaches it: over TCP, no password in the URL."""
        database = self.pg.create_database().partition("@/")[2].partition("?")[0]
        return f"postgresql+psycopg://{self.pg.user}@{self.a.address}:{PG_PORT}/{database}"

    def socket_url(self, tcp_url: str) -> str:
        """The same database through the server's unix socket (for this process, outside the namespaces)."""
        return self.pg.url(tcp_url.rpartition("/")[2])  # the TCP URL ends with the database's name


def _ray_start(host: Host, folder: Path, environment: dict[str, str], *args: str) -> subprocess.Popen[bytes]:
    """``ray start … --block`` on ``host`` (its temp folder ``folder``, its output in ``folder``.log), in a
    private process namespace whose first process it is: killing the returned process (``unshare``;
    ``--kill-child`` passes its death on) ends every process of the node."""
    ray = Path(sys.executable).with_name("ray")
    ray_cmd = [str(ray)] if ray.exists() else [sys.executable, "-m", "ray.scripts.scripts"]
    cmd = [*host.enter(), shutil.which("unshare") or "unshare", "-p", "-f", "--kill-child", "--mount-proc",
           *ray_cmd, "start", "--block", "--node-ip-address", host.address, "--num-cpus", "1",
           "--disable-usage-stats", "--temp-dir", str(folder), "--min-worker-port", str(WORKER_PORTS.start),
           "--max-worker-port", str(WORKER_PORTS.stop - 1), *(x for item in NODE_PORTS.items() for x in map(str, item)),
           *args]
    log = folder.with_suffix(".log")
    with log.open("wb") as out:
        proc = subprocess.Popen(cmd, stdout=out, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, env=environment)
    deadline = time.monotonic() + START_TIMEOUT_S
    while "Ray runtime started" not in log.read_text(errors="replace"):
        if proc.poll() is not None or time.monotonic() > deadline:
            _stop(proc)
            raise RuntimeError(f"ray start on {host.netns} failed:\n{log.read_text(errors='replace')[-3000:]}")
        time.sleep(0.2)
    return proc


def _stop(proc: subprocess.Popen[Any]) -> None:
    if proc.poll() is None:
        proc.kill()
    with contextlib.suppress(subprocess.TimeoutExpired):
        proc.wait(timeout=60)


def _node_processes(proc: subprocess.Popen[Any]) -> list[Any]:
    """The processes of a node started by :func:`_ray_start` (its ``unshare`` and everything under it)."""
    try:
        root = psutil.Process(proc.pid)
        return [root, *root.children(recursive=True)]
    except psutil.NoSuchProcess:
        return []


def _postgres_processes(pg: PgServer) -> list[Any]:
    pid = int((pg.data / "postmaster.pid").read_text().split()[0])
    root = psutil.Process(pid)
    return [root, *root.children(recursive=True)]


@pytest.fixture(scope="module")
def cluster(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Cluster]:
    reason = why_not()
    if reason:
        pytest.skip(reason)
    server = find_server()
    if isinstance(server, str):
        pytest.skip(f"no PostgreSQL server for the two-host test: {server}")
    root = Path(tempfile.mkdtemp(prefix="cp-2h-", dir="/tmp"))  # short: Ray's socket paths have ~100 bytes
    with contextlib.ExitStack() as stack:
        stack.callback(shutil.rmtree, root, True)
        a, b = stack.enter_context(two_hosts())
        server.prefix, server.listen = a.enter(), a.address
        stack.callback(server.remove)
        server.init()
        server.allow_network(network(a))
        server.start()
        token = root / "ray-token"  # Ray's token authentication: the same token on every node and the driver
        token.write_text(secrets.token_hex(32), encoding="utf-8")
        token.chmod(0o600)
        # the suite's conftest sets RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=0 (one-machine Ray, on loopback): here the
        # nodes are on two hosts, confined by their namespaces
        environment = {**env(), "RAY_AUTH_TOKEN_PATH": str(token), "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER": "1",
                       **HEALTH_CHECK}
        head = _ray_start(a, root / "head", environment, "--head", "--port", str(GCS_PORT),
                          "--include-dashboard=false")
        stack.callback(_stop, head)
        config = _grid(root / "grid.yaml")
        run_experiment(load_config(config), root / "local.sqlite", workers=1, progress=False)
        yield Cluster(a, b, server, root, environment, head, snapshot(root / "local.sqlite"))


@pytest.fixture
def worker_node(cluster: Cluster) -> Iterator[subprocess.Popen[bytes]]:
    """A Ray worker node on host B, joined to host A's head (a new one for each test)."""
    folder = Path(tempfile.mkdtemp(prefix="w", dir=cluster.root))  # short: Ray's socket paths have ~100 bytes
    proc = _ray_start(cluster.b, folder, cluster.env, "--address", f"{cluster.a.address}:{GCS_PORT}")
    try:
        yield proc
    finally:
        _stop(proc)


def _driver(cluster: Cluster, store: str) -> tuple[list[str], dict[str, str]]:
    """The driver's command on host A and its environment: the password in a libpq password file."""
    passfile = cluster.root / "pgpass"
    passfile.write_text(f"{cluster.a.address}:{PG_PORT}:*:{cluster.pg.user}:{cluster.pg.password}\n", encoding="utf-8")
    passfile.chmod(0o600)
    cmd = [*cluster.a.enter(), *cli("experiment", "run", str(cluster.root / "grid.yaml"), "--store", store,
                                    "--executor", "ray", "--ray-address", f"{cluster.a.address}:{GCS_PORT}",
                                    "--no-progress")]
    assert cluster.pg.password not in " ".join(cmd)
    return cmd, {**cluster.env, "PGPASSFILE": str(passfile)}


def _check_confined(cluster: Cluster, started: list[Any]) -> None:
    """Every server listens on its namespace's private address or loopback (a wildcard there means those two,
    the namespace's only addresses), on a port docs/cluster.md says to open (or on loopback), and none of the
    processes started here listens in the machine's namespace."""
    for host, own in ((cluster.a, {GCS_PORT, PG_PORT}), (cluster.b, set())):
        assert addresses(host) == {"127.0.0.1/8", "::1/128", f"{host.address}/30"}, (host, addresses(host))
        for address, port, process in listening(host):
            assert address in (host.address, "127.0.0.1", "::1", "*", "0.0.0.0", "::"), (host.netns, address, port, process)
            if address not in ("127.0.0.1", "::1"):
                assert port in own | set(NODE_PORTS.values()) or port in WORKER_PORTS, (host.netns, address, port, process)
    a_ports = {port for _, port, _ in listening(cluster.a)}
    assert {GCS_PORT, PG_PORT} <= a_ports, a_ports
    assert (cluster.a.address, PG_PORT) in {(addr, port) for addr, port, _ in listening(cluster.a)}
    ours = {p.pid for p in started}
    outside = [(address, port, process) for address, port, process in listening(None)
               if {int(pid) for pid in re.findall(r"pid=(\d+)", process)} & ours]
    assert outside == [], outside


def test_a_grid_on_two_hosts_equals_a_local_run(cluster: Cluster, worker_node: subprocess.Popen[bytes]) -> None:
    store = cluster.store_url()
    cmd, environment = _driver(cluster, store)
    seen_on_b = 0
    with subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=environment) as proc:
        try:
            while proc.poll() is None:  # the servers are checked while they all run, the driver too
                if not seen_on_b:
                    seen_on_b = len([p for p in _node_processes(worker_node) if _plays(p)])
                    if seen_on_b:
                        _check_confined(cluster, [*_node_processes(cluster.head), *_node_processes(worker_node),
                                                  *_postgres_processes(cluster.pg), psutil.Process(proc.pid)])
                time.sleep(0.05)
            out, err = proc.communicate(timeout=60)
        finally:
            _stop(proc)
    assert proc.returncode == 0, err[-3000:]
    assert seen_on_b, f"host B never played an episode: {err[-2000:]}"
    assert f"{len(cluster.local)} episodes played, 0 already stored" in out, out
    a, b = snapshot(cluster.socket_url(store)), cluster.local
    assert a == b, first_difference(a, b)


def _plays(process: Any) -> bool:
    """A Ray worker that plays an episode (its title is ray::_play_registered while it does; else ray::IDLE)."""
    try:
        cmdline = process.cmdline()
    except (psutil.NoSuchProcess, psutil.AccessDenied):
        return False
    return bool(cmdline) and cmdline[0].startswith("ray::_play_registered")


def test_a_lost_host_s_episodes_are_played_again_later_on_the_other(cluster: Cluster,
                                                                     worker_node: subprocess.Popen[bytes]) -> None:
    store = cluster.store_url()
    cmd, environment = _driver(cluster, store)

    def host_b_playing(proc: subprocess.Popen[str]) -> Any:
        # host B is killed (its node's first process: the whole node ends) once it plays an episode
        return psutil.Process(worker_node.pid) if any(_plays(p) for p in _node_processes(worker_node)) else None

    proc, killed = run_and_kill(cmd, host_b_playing, environment)
    assert killed == worker_node.pid, f"host B was never seen playing an episode: {proc.stderr[-2000:]}"
    worker_node.wait(timeout=60)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "failed:" not in proc.stderr, proc.stderr[-3000:]
    assert f"{len(cluster.local)} episodes played, 0 already stored" in proc.stdout, proc.stdout
    # each replay waited as RETRY_DELAY says: 5 s before the second try, 10 s before the third
    replays = re.findall(r"episode (\S+): its worker or node died \(.*\); played again in (\d+) s \(try (\d) of 3\)",
                         proc.stderr)
    assert replays, proc.stderr[-3000:]
    assert all(float(delay) == RETRY_DELAY.before(int(attempt) - 1) for _, delay, attempt in replays), replays
    assert stored_count(cluster.socket_url(store)) == len(cluster.local)
    a, b = snapshot(cluster.socket_url(store)), cluster.local
    assert a == b, first_difference(a, b)


def test_a_host_cut_off_from_the_network_has_its_episodes_played_again_on_the_other(
        cluster: Cluster, worker_node: subprocess.Popen[bytes]) -> None:
    """Host B's link goes down while it plays an episode; its processes live on. Ray declares the node dead (its
    health check), but the task B held never fails: the driver gives it up DEAD_NODE_GRACE_S later and plays it
    again on host A. Before, the run waited for ever (it had not ended 80 s after the node was declared dead)."""
    store = cluster.store_url()
    cmd, environment = _driver(cluster, store)
    link = ["ip", "-n", cluster.b.netns, "link", "set", "dev", cluster.b.device]
    try:
        with subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=environment) as proc:
            try:
                deadline = time.monotonic() + START_TIMEOUT_S
                while not any(_plays(p) for p in _node_processes(worker_node)):
                    assert proc.poll() is None and time.monotonic() < deadline, "host B never played an episode"
                    time.sleep(0.05)
                subprocess.run([*link, "down"], check=True, timeout=60)
                out, err = proc.communicate(timeout=START_TIMEOUT_S + 3 * DEAD_NODE_GRACE_S)
            finally:
                _stop(proc)
    finally:
        subprocess.run([*link, "up"], check=False, timeout=60)
    assert worker_node.poll() is None, "host B's node was to stay alive, cut off"
    assert proc.returncode == 0, err[-3000:]
    assert f"{len(cluster.local)} episodes played, 0 already stored" in out, out
    assert re.search(rf"its worker or node died \(NodeDiedError: node {re.escape(cluster.b.address)} was declared dead",
                     err), err[-3000:]
    a, b = snapshot(cluster.socket_url(store)), cluster.local
    assert a == b, first_difference(a, b)
