"""Connections are bounded (issue 11, item 5), against a real server.

Silent and slow clients are closed after ``connection_idle_s`` (or the header deadline);
connections past ``max_connections`` get a 503 and are closed; the connections already open
keep being served, and a streamed response is never cut for the client's silence.
"""

from __future__ import annotations

import socket
import time

import httpx
import pytest

from tests.service_support.api import FAST, submit, upload_id, wait_until
from tests.service_support.fixtures import server_factory_fixture
from tests.service_support.stl import binary_stl, box_triangles

pytestmark = pytest.mark.server

server = server_factory_fixture()
IDLE_S = 1.5


def _open(port: int, first: bytes = b"") -> socket.socket:
    sock = socket.create_connection(("127.0.0.1", port), timeout=30)
    if first:
        sock.sendall(first)
    return sock


def _closed_by_server(sock: socket.socket, within: float) -> bool:
    """Whether the server closes this connection (EOF) within ``within`` seconds."""
    sock.settimeout(within)
    try:
        while True:
            chunk = sock.recv(65536)
            if not chunk:
                return True
    except TimeoutError:
        return False
    except ConnectionResetError:
        return True


def test_silent_and_slow_clients_are_closed_and_healthz_keeps_answering(server):
    svc = server(workers=1, connection_idle_s=IDLE_S, header_timeout_s=4 * IDLE_S)
    with httpx.Client(base_url=svc.base_url, timeout=30) as kept:
        assert kept.get("/healthz").status_code == 200  # a connection opened beforehand
        silent = [_open(svc.port) for _ in range(20)]
        partial = [_open(svc.port, b"GET /healthz HTTP/1.1\r\nHost: x\r\nX-A") for _ in range(20)]
        body = [_open(svc.port, b"POST /v1/meshes HTTP/1.1\r\nHost: x\r\n"
                                b"Content-Type: model/stl\r\nContent-Length: 5000\r\n\r\nsolid")
                for _ in range(5)]
        assert kept.get("/healthz").status_code == 200
        for sock in silent + partial + body:
            assert _closed_by_server(sock, within=30), "a stalled connection stayed open"
            sock.close()
        assert kept.get("/healthz").status_code == 200


def test_a_trickle_of_header_bytes_meets_the_header_deadline(server):
    svc = server(workers=1, connection_idle_s=IDLE_S, header_timeout_s=2 * IDLE_S)
    sock = _open(svc.port, b"GET /healthz HTTP/1.1\r\n")
    started = time.monotonic()
    closed = False
    while time.monotonic() - started < 60 and not closed:
        try:
            sock.sendall(b"X")  # one byte, well inside the idle timeout each time
        except (BrokenPipeError, ConnectionResetError):
            closed = True
            break
        closed = _closed_by_server(sock, within=IDLE_S / 3)
    assert closed, "a connection trickling header bytes was never closed"
    sock.close()


def test_connections_past_the_cap_get_503_and_open_ones_are_served(server):
    svc = server(workers=1, max_connections=30, connection_idle_s=60, header_timeout_s=120)
    with httpx.Client(base_url=svc.base_url, timeout=30) as kept:
        assert kept.get("/healthz").status_code == 200
        hogs = [_open(svc.port) for _ in range(40)]
        refused = 0
        for sock in hogs:
            sock.settimeout(0.2)
            try:
                refused += sock.recv(4096).startswith(b"HTTP/1.1 503")
            except TimeoutError:
                pass
        assert refused >= 10, refused
        for _ in range(5):
            assert kept.get("/healthz").status_code == 200
        for sock in hogs:
            sock.close()
    with httpx.Client(base_url=svc.base_url, timeout=30) as fresh:  # room again
        wait_until(lambda: _status(fresh), lambda s: s == 200, timeout=30)


def _status(client: httpx.Client) -> int:
    try:
        return client.get("/healthz").status_code
    except httpx.TransportError:
        return 0


def test_a_long_wait_is_not_cut_for_the_clients_silence(server):
    svc = server(workers=1, connection_idle_s=0.5, header_timeout_s=2)
    with svc.client() as c:
        mesh_id = upload_id(c, binary_stl(box_triangles()))
        job = submit(c, mesh_id, **FAST)
        # An SSE stream: the server writes, the client sends nothing for many idle periods.
        with c.stream("GET", f"/v1/jobs/{job['id']}/events") as stream:
            events = [line for line in stream.iter_lines() if line.startswith("event:")]
        assert events and events[-1] == "event: end", events
