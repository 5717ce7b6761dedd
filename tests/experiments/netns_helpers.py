"""Two "hosts" on one machine for the tests: two network namespaces joined by a veth pair.

Each namespace has ``lo`` and its end of the pair, with a private address of one /30 (``10.231.N.1`` and
``.2``) and no IPv6 link-local address: whatever listens inside one, even on every interface, is reachable from
the other namespace and from its own loopback only, never from the machine's interfaces. Names carry this
process's pid and a random part, so two suites on one machine never share a namespace or a device; the
namespaces and the pair are removed when :func:`two_hosts` ends, however it ends.

Building them needs root (``ip netns add``); :func:`why_not` says, in one line, why they cannot be built here.
"""

from __future__ import annotations

import contextlib
import ipaddress
import os
import secrets
import shutil
import subprocess
from collections.abc import Iterator
from dataclasses import dataclass

#: Seconds an ``ip``/``ss`` command may take: it tells a hang from a slow machine, never a speed.
COMMAND_TIMEOUT_S = 60


@dataclass(frozen=True)
class Host:
    """One namespace: its name, its private address and its end of the veth pair."""

    netns: str
    address: str
    device: str

    def enter(self) -> tuple[str, ...]:
        """A command prefix that runs its command in this namespace (``nsenter`` execs it: same pid)."""
        return (_tool("nsenter"), f"--net=/run/netns/{self.netns}")


def _tool(name: str) -> str:
    found = shutil.which(name) or shutil.which(name, path="/usr/sbin:/sbin:/usr/bin:/bin")
    if found is None:
        raise FileNotFoundError(name)
    return found


def why_not() -> str | None:
    """Why the two namespaces cannot be built here (one line), or None."""
    missing = [t for t in ("ip", "nsenter", "unshare", "ss") if shutil.which(t) is None
               and shutil.which(t, path="/usr/sbin:/sbin:/usr/bin:/bin") is None]
    if missing:
        return f"the two-host test builds network namespaces with {', '.join(missing)}, not installed (iproute2, util-linux)"
    if os.geteuid() != 0:
        return f"the two-host test builds network namespaces and a veth pair (ip netns add): needs root, not uid {os.geteuid()}"
    return None


def _ip(*args: str, check: bool = True) -> subprocess.CompletedProcess[str]:
    result = subprocess.run([_tool("ip"), *args], capture_output=True, text=True, timeout=COMMAND_TIMEOUT_S)
    if check and result.returncode != 0:
        raise RuntimeError(f"ip {' '.join(args)} failed ({result.returncode}): {result.stderr.strip()}")
    return result


@contextlib.contextmanager
def two_hosts() -> Iterator[tuple[Host, Host]]:
    """Two namespaces joined by a veth pair (see the module docstring); removed on exit."""
    tag = f"{os.getpid() % 10000:04d}{secrets.token_hex(2)}"
    net = ipaddress.ip_network(f"10.231.{secrets.randbelow(256)}.{4 * secrets.randbelow(64)}/30")
    first, second = (str(a) for a in net.hosts())
    a = Host(f"cp-{tag}-a", first, f"cp{tag}a")
    b = Host(f"cp-{tag}-b", second, f"cp{tag}b")
    made: list[str] = []
    try:
        for host in (a, b):
            _ip("netns", "add", host.netns)
            made.append(host.netns)
        _ip("link", "add", a.device, "type", "veth", "peer", "name", b.device)
        for host in (a, b):
            _ip("link", "set", host.device, "netns", host.netns)
            _ip("-n", host.netns, "link", "set", host.device, "addrgenmode", "none")  # no IPv6 link-local address
            _ip("-n", host.netns, "addr", "add", f"{host.address}/{net.prefixlen}", "dev", host.device)
            _ip("-n", host.netns, "link", "set", "lo", "up")
            _ip("-n", host.netns, "link", "set", host.device, "up")
        yield a, b
    finally:
        if made:
            _ip("-n", a.netns, "link", "del", a.device, check=False)  # either end removes the pair
        for name in made:
            _ip("netns", "del", name, check=False)


def network(host: Host) -> str:
    """The /30 both hosts are on (``10.231.N.M/30``)."""
    return str(ipaddress.ip_interface(f"{host.address}/30").network)


def addresses(host: Host) -> set[str]:
    """Every address of every interface in the namespace (``ADDR/PREFIX``)."""
    out = _ip("-n", host.netns, "-o", "addr", "show").stdout
    return {line.split()[3] for line in out.splitlines() if len(line.split()) > 3}


def listening(host: Host | None) -> list[tuple[str, int, str]]:
    """The TCP sockets listening in the namespace (the machine's own namespace for None):
    (local address, port, ``ss``'s process column)."""
    cmd = [*(host.enter() if host else ()), _tool("ss"), "-H", "-ltnp"]
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=COMMAND_TIMEOUT_S, check=True).stdout
    found = []
    for line in out.splitlines():
        fields = line.split()
        if len(fields) < 4:
            continue
        address, _, port = fields[3].rpartition(":")
        found.append((address.strip("[]").split("%")[0], int(port), " ".join(fields[5:])))
    return found
