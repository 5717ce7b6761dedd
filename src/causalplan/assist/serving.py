"""What ``causalplan serve`` gives its clients, one and all (:class:`ServeLimits`), and the HTTP server
that holds a connection to them (uvicorn, with a deadline for receiving each request).

uvicorn's own limits are used where they fit: ``timeout_keep_alive`` (an idle connection between
requests), h11's 16 KiB cap on a request's line and headers. Its ``limit_concurrency`` does not fit: it
counts open connections, not only requests, so a burst of connections (or slow ones) past it has every
request refused, a person's too; the app bounds the requests with a body it handles at once instead
(:attr:`ServeLimits.bodies`: the memory their bodies take).

What uvicorn has no limit for is a client that sends its request slowly: the keep-alive timer is
cancelled by every byte received, so a connection sending a header a byte a second (slowloris) was
held for as long as the client liked, and a fresh connection that sends nothing at all forever.
:func:`server_config` therefore runs uvicorn's h11 protocol with a deadline of its own: a request's
line and headers must be in within :attr:`ServeLimits.header_s` of the connection (or of the previous
response), its body within :attr:`ServeLimits.body_s` of its headers; else the connection is answered
``408 Request Timeout`` and closed. Nothing is logged for it (a line each would let a client fill the
log).
"""

from __future__ import annotations

import asyncio
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    import uvicorn


@dataclass(frozen=True)
class ServeLimits:
    """The web app's bounds (``causalplan serve`` options, docs/decisions.md)."""

    #: Planner work running at once (starting a session, planning a step): one thread each.
    jobs: int = 4
    #: Work waiting for a free thread beyond those; more is refused (503 with ``Retry-After``).
    queue: int = 32
    #: Starts of one client address not finished yet; one more is refused (429 with ``Retry-After``).
    starts_per_client: int = 4
    #: Sessions kept in memory; past this the least recently used leave it (their state is in the store).
    keep_sessions: int = 64
    #: A session unused this long leaves memory (seconds).
    idle_s: float = 300.0
    #: The seconds a client is told to wait (``Retry-After``) when the work or its starts are refused.
    retry_after_s: int = 5
    #: Requests with a body (a form, an upload of up to 1 MiB) handled at once; one more is refused (503
    #: with ``Retry-After``) before its body is read. Pages (GET) are not counted.
    bodies: int = 128
    #: Seconds to receive a request's line and headers (from the connection, or the previous response).
    header_s: float = 10.0
    #: Seconds to receive a request's body, from its headers.
    body_s: float = 30.0
    #: Seconds an idle connection is kept between requests (uvicorn's ``timeout_keep_alive``).
    keep_alive_s: int = 5

    def __post_init__(self) -> None:
        for name in ("jobs", "starts_per_client", "keep_sessions", "retry_after_s", "bodies", "keep_alive_s"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be at least 1, not {getattr(self, name)}")
        for name in ("queue", "idle_s", "header_s", "body_s"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be at least 0, not {getattr(self, name)}")


#: What a client that sent its request too slowly is answered before the connection is closed.
_TIMED_OUT = (b"HTTP/1.1 408 Request Timeout\r\ncontent-type: text/plain; charset=utf-8\r\nconnection: close\r\n"
              b"content-length: %d\r\n\r\n%s")


def timed_protocol(limits: ServeLimits) -> type[asyncio.Protocol]:
    """uvicorn's h11 protocol with a deadline for receiving each request (the module's docstring)."""
    import h11
    from uvicorn.protocols.http.h11_impl import H11Protocol

    class TimedH11Protocol(H11Protocol):
        _deadline: asyncio.TimerHandle | None = None
        _waiting_for = ""

        def _arm(self, what: str, seconds: float) -> None:
            self._disarm()
            self._waiting_for = what
            self._deadline = self.loop.call_later(seconds, self._expired)

        def _disarm(self) -> None:
            if self._deadline is not None:
                self._deadline.cancel()
                self._deadline = None
            self._waiting_for = ""

        def _follow(self) -> None:
            """Arm, move or lift the deadline after what was received: the headers, the body, all of it."""
            if self.transport is None or self.transport.is_closing():
                self._disarm()
                return
            state = self.conn.their_state
            if state is h11.IDLE:
                if self._waiting_for != "headers":
                    self._arm("headers", limits.header_s)
            elif state is h11.SEND_BODY:
                if self._waiting_for != "body":
                    self._arm("body", limits.body_s)
            else:  # the whole request is in (or the connection is done with)
                self._disarm()

        def _expired(self) -> None:
            what = self._waiting_for
            self._deadline = None
            if self.transport.is_closing():
                return
            seconds = limits.header_s if what == "headers" else limits.body_s
            cycle = self.cycle if what == "body" else None
            if cycle is None or not cycle.response_started:
                message = f"the request's {what} did not arrive within {seconds:g} s".encode()
                self.transport.write(_TIMED_OUT % (len(message), message))
            if cycle is not None:  # the app reading the body is told the client is gone (and logs nothing)
                cycle.disconnected = True
                cycle.message_event.set()
            self.transport.close()

        def connection_made(self, transport: Any) -> None:
            super().connection_made(transport)
            self._follow()

        def data_received(self, data: bytes) -> None:
            super().data_received(data)
            self._follow()

        def on_response_complete(self) -> None:
            super().on_response_complete()
            self._follow()  # the next request's headers (uvicorn's keep-alive timer closes an idle connection first)

        def connection_lost(self, exc: Exception | None) -> None:
            self._disarm()
            super().connection_lost(exc)

    return TimedH11Protocol


def server_config(app: Any, limits: ServeLimits, **options: Any) -> uvicorn.Config:
    """The uvicorn configuration ``causalplan serve`` runs ``app`` with (``options``: host, port… for tests)."""
    import uvicorn

    return uvicorn.Config(app, http=timed_protocol(limits), timeout_keep_alive=limits.keep_alive_s,
                          log_level="warning", **options)
