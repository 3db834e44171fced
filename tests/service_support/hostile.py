"""Hostile and broken inputs for the reliability tests, and raw-socket HTTP for the ones an
HTTP client library will not send (a false Content-Length, half a body, then a hang-up).
"""

from __future__ import annotations

import io
import socket
import struct
import zipfile

import numpy as np

from .stl import ascii_stl, binary_stl, box_triangles

BOX = box_triangles((3.0, 2.0, 1.0), 1)  # 48 triangles
BOX_STL = binary_stl(BOX)
BOX_ASCII = ascii_stl(BOX).decode()

PROBLEM_JSON = "application/problem+json"


def png_bytes() -> bytes:
    """A real (tiny) PNG: signature, IHDR, IDAT, IEND."""
    import zlib

    def chunk(kind: bytes, data: bytes) -> bytes:
        return (struct.pack(">I", len(data)) + kind + data
                + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF))

    ihdr = struct.pack(">IIBBBBB", 1, 1, 8, 0, 0, 0, 0)
    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr)
            + chunk(b"IDAT", zlib.compress(b"\x00\x00")) + chunk(b"IEND", b""))


def zip_bytes() -> bytes:
    """A ZIP archive that holds a valid STL: still not an STL."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        zf.writestr("part.stl", BOX_STL)
    return buf.getvalue()


def header_claims(count: int, total: int = 200) -> bytes:
    """A binary STL header claiming ``count`` triangles, padded to ``total`` bytes."""
    return b"\0" * 80 + struct.pack("<I", count) + b"\0" * (total - 84)


def ascii_with_vertex(value: str) -> bytes:
    """The ASCII box with its first coordinate replaced by ``value``."""
    head, sep, tail = BOX_ASCII.partition("vertex ")
    first, _, rest = tail.partition(" ")
    return (head + sep + value + " " + rest).encode()


def two_bodies() -> bytes:
    return binary_stl(np.concatenate([BOX, BOX + np.array([10.0, 0.0, 0.0])]))


def inverted() -> bytes:
    return binary_stl(BOX[:, ::-1])


def non_manifold() -> bytes:
    """The box plus a fin sharing one edge with it (three faces on that edge)."""
    fin = np.array([[BOX[0][0], BOX[0][1], BOX[0][0] + np.array([0.0, 0.0, 5.0])]])
    return binary_stl(np.concatenate([BOX, fin]))


# -- raw HTTP -------------------------------------------------------------------------------

def raw_exchange(port: int, head: bytes, chunks=(), *, read: bool = True,
                 timeout: float = 30.0) -> bytes:
    """Send ``head`` and ``chunks`` on a fresh connection; return all bytes until EOF.

    Reading until EOF proves the server closed the connection (``Connection: close``); a
    server that held it open would make this wait for ``timeout`` and fail.
    """
    with socket.create_connection(("127.0.0.1", port), timeout=timeout) as sock:
        sock.sendall(head)
        for chunk in chunks:
            try:
                sock.sendall(chunk)
            except (BrokenPipeError, ConnectionResetError):
                break  # the server answered and closed already: what we test for
        if not read:
            return b""
        data = b""
        while True:
            try:
                part = sock.recv(65536)
            except ConnectionResetError:
                break
            if not part:
                break
            data += part
        return data


def half_upload_then_hang_up(port: int, path: str, total: int, sent: int,
                             content_type: str = "model/stl", extra: bytes = b"",
                             body_prefix: bytes = b"") -> None:
    """Announce ``total`` body bytes, send ``sent`` of them, close the socket."""
    head = (f"POST {path} HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: {content_type}\r\n"
            f"Content-Length: {total}\r\n").encode() + extra + b"\r\n"
    body = body_prefix + b"\0" * max(0, sent - len(body_prefix))
    with socket.create_connection(("127.0.0.1", port), timeout=10) as sock:
        sock.sendall(head + body[:sent])


def status_of(response: bytes) -> int:
    return int(response.split(b" ", 2)[1]) if response.startswith(b"HTTP/") else 0
