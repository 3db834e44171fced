"""Bounded HTTP connections: uvicorn's protocol with an idle timeout and a connection cap.

uvicorn times out only idle keep-alive connections *between* requests. A client that opens
a connection and sends nothing, or sends its headers or body a byte at a time, holds a file
descriptor for as long as it likes; about 20,000 of them exhausted the process's descriptors
and ``/healthz`` was refused (issue 11). This protocol adds, per connection:

- an idle timeout while the server waits for the client (headers or body): no byte for
  ``idle_s`` and the connection is closed;
- a header deadline: a request's headers must be complete ``header_timeout_s`` after its
  first byte (a trickle of one byte per few seconds never ends otherwise);
- a cap on open connections, kept below the descriptor limit: a connection past the cap
  gets a ``503`` with ``Retry-After`` and is closed at once, so descriptors are left for the
  database, uploads and workers, and the connections already open keep being served.

A response the app is still producing (an SSE stream, a long ``?wait=``) is never cut: the
client owes no bytes then.
"""

from __future__ import annotations

import resource
import time

from uvicorn.protocols.http.httptools_impl import HttpToolsProtocol

__all__ = ["bounded_protocol", "connection_cap"]

#: Descriptors kept free for everything that is not a client connection.
DESCRIPTOR_RESERVE = 256

_BUSY_BODY = (b'{"type":"about:blank","title":"Service Unavailable","status":503,'
              b'"detail":"too many open connections; retry later"}')
_BUSY = (b"HTTP/1.1 503 Service Unavailable\r\ncontent-type: application/problem+json\r\n"
         b"retry-after: 1\r\nconnection: close\r\ncontent-length: %d\r\n\r\n%s"
         % (len(_BUSY_BODY), _BUSY_BODY))


def connection_cap(max_connections: int) -> int:
    """``max_connections``, lowered to fit under this process's descriptor limit."""
    soft, _ = resource.getrlimit(resource.RLIMIT_NOFILE)
    if soft == resource.RLIM_INFINITY:
        return max_connections
    return max(1, min(max_connections, soft - DESCRIPTOR_RESERVE))


def bounded_protocol(idle_s: float, header_timeout_s: float, max_connections: int):
    """A uvicorn ``http`` protocol class with these bounds (see the module docstring)."""
    cap = connection_cap(max_connections)

    class BoundedHttpToolsProtocol(HttpToolsProtocol):
        def connection_made(self, transport) -> None:
            super().connection_made(transport)
            now = time.monotonic()
            self._last_byte = now
            self._request_began: float | None = now
            self._idle_timer = None
            if len(self.connections) > cap:
                transport.write(_BUSY)
                transport.close()
                return
            self._arm(idle_s)

        def data_received(self, data: bytes) -> None:
            now = time.monotonic()
            self._last_byte = now
            if self._request_began is None and self._between_requests():
                self._request_began = now
            super().data_received(data)

        def on_headers_complete(self) -> None:
            self._request_began = None
            super().on_headers_complete()

        def on_response_complete(self) -> None:
            super().on_response_complete()
            # The next request's header deadline starts with its first byte.
            self._request_began = None

        def connection_lost(self, exc) -> None:
            if self._idle_timer is not None:
                self._idle_timer.cancel()
                self._idle_timer = None
            super().connection_lost(exc)

        def _between_requests(self) -> bool:
            return self.cycle is None or self.cycle.response_complete

        def _waiting_for_client(self) -> bool:
            # Headers not complete yet, or the request body not fully received.
            return self._between_requests() or self.cycle.more_body

        def _arm(self, delay: float) -> None:
            self._idle_timer = self.loop.call_later(max(0.05, delay), self._check)

        def _check(self) -> None:
            self._idle_timer = None
            if self.transport.is_closing():
                return
            now = time.monotonic()
            if self._waiting_for_client():
                idle = now - self._last_byte
                began = self._request_began
                late = began is not None and now - began >= header_timeout_s
                if idle >= idle_s or late:
                    self.transport.close()
                    return
                left = idle_s - idle
                if began is not None:
                    left = min(left, header_timeout_s - (now - began))
                self._arm(left)
            else:
                self._arm(idle_s)

    BoundedHttpToolsProtocol.cap = cap
    return BoundedHttpToolsProtocol
