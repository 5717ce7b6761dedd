"""Ray instances for tests, confined to loopback: each runs in a private network (and process) namespace.

Ray listens on every interface even when told ``--node-ip-address=127.0.0.1``; inside a network namespace of
its own, whose only interface is ``lo``, nothing it opens can be reached from (or reach) another address. The
process namespace ends every process Ray started when the command ends, however it ends.
"""

from __future__ import annotations

import functools
import os
import shutil
import socket
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


@functools.cache
def private_network_prefix() -> tuple[str, ...] | None:
    """A command prefix that runs its command in private network and process namespaces with ``lo`` up
    (as root: ``unshare -n``; else in a user namespace, ``unshare -r -n``), or None where none can be made."""
    unshare, ip = shutil.which("unshare"), shutil.which("ip")
    if unshare is None or ip is None:
        return None
    for user in ((), ("-r",)):
        prefix = (unshare, *user, "-n", "-p", "-f", "--mount-proc", "sh", "-c", f'{ip} link set lo up && exec "$@"', "sh")
        try:
            probe = subprocess.run([*prefix, "true"], capture_output=True, timeout=30)
        except (OSError, subprocess.TimeoutExpired):
            continue
        if probe.returncode == 0:
            return prefix
    return None


def cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "causalplan", *args]


def env() -> dict[str, str]:
    """The environment of a confined command: this checkout's sources first, no Ray address inherited."""
    out = {k: v for k, v in os.environ.items() if k != "RAY_ADDRESS"}
    out["PYTHONPATH"] = os.pathsep.join([str(ROOT / "src"), *filter(None, [os.environ.get("PYTHONPATH")])])
    out["RAY_USAGE_STATS_ENABLED"] = "0"
    return out


def free_port() -> int:
    """A loopback port nothing listens on (bound, then released)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])
