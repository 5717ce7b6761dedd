"""Is a process still the one that was? A pid alone cannot tell: it may be gone, a zombie, or reused by
another process since. Its start time (clock ticks since boot, ``/proc/PID/stat``) tells them apart where the
system gives it. Used by the store's leases (a dead run's episodes are taken over at once) and the response
cache's requests in flight (an identical request waits for a live sender only).

A pid is checked only by a process of the same host identity (:func:`host_id`: the machine, its boot and the
pid namespace): another machine of the same host name, or a container in its own pid namespace, has its own
pids, and its processes are judged by their heartbeats."""

from __future__ import annotations

import functools
import hashlib
import os
import socket


def proc_stat(pid: int) -> list[str] | None:
    """The fields of ``/proc/PID/stat`` after the command name (state first), or None (no such process, no /proc)."""
    try:
        with open(f"/proc/{pid}/stat", encoding="ascii", errors="replace") as f:
            return f.read().rsplit(")", 1)[1].split()
    except (OSError, IndexError):
        return None


def start_ticks(pid: int) -> str:
    """When process ``pid`` started (clock ticks since boot, from /proc), or "" where that is unknown."""
    fields = proc_stat(pid)
    return fields[19] if fields is not None and len(fields) > 19 else ""


def pid_alive(pid: int) -> bool:
    """Whether a process of this pid exists (a zombie does: see :func:`is_gone`)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:  # PermissionError: someone else's live process
        return True
    return True


def is_gone(pid: int, started: str = "") -> bool:
    """Whether the process ``pid`` (that started at ``started`` ticks, "" if unknown) is gone on this machine: no
    such pid, a zombie (killed, not yet reaped: a signal to it still succeeds), or a pid now another process's."""
    if not pid_alive(pid):
        return True
    fields = proc_stat(pid)
    if fields is None:
        return False  # no /proc: the pid is alive, nothing more is known
    if fields[0] in ("Z", "X"):
        return True
    return bool(started) and len(fields) > 19 and fields[19] != started


#: What separates a host name from the digest of its identity in :func:`host_id` (no host name holds it).
HOST_ID_SEP = "#"


def _first_line(*paths: str) -> str:
    for path in paths:
        try:
            with open(path, encoding="ascii", errors="replace") as f:
                text = f.readline().strip()
        except OSError:
            continue
        if text:
            return text
    return ""


def _pid_namespace() -> str:
    """This process's pid namespace (``pid:[4026531836]``), or "" where /proc does not show this process by the pid
    it has (a /proc of another pid namespace mounted here: its pids are not ours to check)."""
    try:
        if int(os.readlink("/proc/self")) != os.getpid():
            return ""
        return os.readlink("/proc/self/ns/pid")
    except (OSError, ValueError):
        return ""


@functools.cache
def host_id() -> str:
    """This host as leases and requests in flight name it: ``HOSTNAME#DIGEST``, the digest (12 hex digits) of the
    machine id (``/etc/machine-id``), the boot id and the pid namespace, so machines cloned from one image,
    containers sharing a host name (host networking) and two pid namespaces of one machine are told apart, and a
    process's pid means something only to a process of the same id (:func:`same_host`). Where any of it is
    unknown (no /proc: not Linux), the host name alone, which :func:`same_host` trusts for nothing."""
    name = socket.gethostname()
    machine = _first_line("/etc/machine-id", "/var/lib/dbus/machine-id")
    boot = _first_line("/proc/sys/kernel/random/boot_id")
    namespace = _pid_namespace()
    if not (machine and boot and namespace):
        return name
    digest = hashlib.sha256(f"{machine}\n{boot}\n{namespace}".encode()).hexdigest()[:12]
    return f"{name}{HOST_ID_SEP}{digest}"


def same_host(host: str) -> bool:
    """Whether ``host`` (a :func:`host_id` another process wrote) is this process's host, machine, boot and pid
    namespace alike: only then are its pids this process's to check (:func:`is_gone`); else heartbeats tell."""
    return HOST_ID_SEP in host and host == host_id()


def host_name(host: str) -> str:
    """The host name of a :func:`host_id` (what a person reads)."""
    return host.split(HOST_ID_SEP, 1)[0]
