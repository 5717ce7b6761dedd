"""The two-host test's namespaces: why they cannot be built (one line), and that they are gone however the
test using them ends."""

from __future__ import annotations

import errno
import subprocess
import sys

import netns_helpers
import pytest
from netns_helpers import addresses, listening, two_hosts, why_not


def test_not_root_is_one_line(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(netns_helpers.os, "geteuid", lambda: 1000)
    reason = why_not()
    assert reason == "the two-host test builds network namespaces and a veth pair (ip netns add): needs root, not uid 1000"


def test_a_missing_tool_is_named(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(netns_helpers.shutil, "which", lambda name, path=None: None if name == "ip" else f"/bin/{name}")
    assert why_not() == "the two-host test builds network namespaces with ip, not installed (iproute2, util-linux)"


def _namespaces() -> str:
    return subprocess.run(["ip", "netns", "list"], capture_output=True, text=True, check=True).stdout


def test_the_namespaces_are_private_and_removed_even_when_the_test_fails() -> None:
    reason = why_not()
    if reason:
        pytest.skip(reason)

    class Boom(Exception):
        pass

    with pytest.raises(Boom), two_hosts() as (a, b):
        names = (a.netns, b.netns)
        assert all(name in _namespaces() for name in names)
        assert addresses(a) == {"127.0.0.1/8", "::1/128", f"{a.address}/30"}
        assert addresses(b) == {"127.0.0.1/8", "::1/128", f"{b.address}/30"}
        assert listening(a) == [] and listening(b) == []  # a new namespace: nothing listens
        ping = subprocess.run([*a.enter(), sys.executable, "-c", "import socket; s = socket.socket(); "
                               f"s.settimeout(20); print(s.connect_ex(('{b.address}', 9)))"],
                              capture_output=True, text=True, timeout=60)
        # the other host answers: connection refused (nothing listens on port 9 there)
        assert ping.stdout.strip() == str(errno.ECONNREFUSED), ping
        raise Boom
    assert not any(name in _namespaces() for name in names)
    links = subprocess.run(["ip", "-o", "link"], capture_output=True, text=True, check=True).stdout
    assert a.device not in links and b.device not in links
