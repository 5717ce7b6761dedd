"""Is a process still the one that was? A pid alone cannot tell: it may be gone, a zombie, or reused by
another process since. Its start time (clock ticks since boot, ``/proc/PID/stat``) tells them apart where the
system gives it. Used by the store's leases (a dead run's episodes are taken over at once) and the response
cache's requests in flight (an identical request waits for a live sender only)."""

from __future__ import annotations

import os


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
