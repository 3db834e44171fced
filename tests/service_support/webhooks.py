"""A webhook receiver for the tests, and its own Standard Webhooks signature check.

Written from the specification (standardwebhooks.com), with hmac and base64 only: nothing
is imported from the service, so a signing bug there cannot cancel out here.
"""

from __future__ import annotations

import base64
import hashlib
import hmac
import json
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

__all__ = ["Receiver", "expected_signature", "verified"]


def expected_signature(secret: str, msg_id: str, timestamp: str, body: bytes) -> str:
    """``v1,`` + base64(HMAC-SHA256(base64-decoded secret after ``whsec_``, id.ts.body))."""
    assert secret.startswith("whsec_")
    key = base64.b64decode(secret[len("whsec_"):])
    mac = hmac.new(key, msg_id.encode() + b"." + timestamp.encode() + b"." + body,
                   hashlib.sha256).digest()
    return "v1," + base64.b64encode(mac).decode()


def verified(secret: str, headers: dict, body: bytes, tolerance_s: float = 300) -> bool:
    """The receiver's check: some listed v1 signature matches, the timestamp is recent."""
    msg_id, ts = headers["webhook-id"], headers["webhook-timestamp"]
    if abs(time.time() - int(ts)) > tolerance_s:
        return False
    want = expected_signature(secret, msg_id, ts, body)
    return any(hmac.compare_digest(want, sig) for sig in headers["webhook-signature"].split())


class Receiver:
    """A loopback HTTP server that records every POST and answers ``self.status``."""

    def __init__(self, port: int = 0):
        self.status = 500
        #: Extra headers of every answer (a Location for a redirect).
        self.answer_headers: dict[str, str] = {}
        #: When set, the answer is written one byte every this many seconds (a tarpit).
        self.drip_s = 0.0
        self.requests: list[dict] = []
        self._lock = threading.Lock()
        self.port = port
        self._server = None
        self.up()

    def up(self) -> None:
        receiver = self

        class Handler(BaseHTTPRequestHandler):
            def do_POST(self):  # noqa: N802 (http.server's naming)
                body = self.rfile.read(int(self.headers.get("Content-Length", 0)))
                status = receiver.status
                with receiver._lock:
                    receiver.requests.append({
                        "path": self.path, "body": body, "answered": status,
                        "headers": {k.lower(): v for k, v in self.headers.items()}})
                if receiver.drip_s:
                    answer = f"HTTP/1.1 {status} OK\r\nContent-Length: 2\r\n\r\nok".encode()
                    try:
                        for i in range(len(answer)):
                            self.wfile.write(answer[i:i + 1])
                            time.sleep(receiver.drip_s)
                    except OSError:
                        pass  # the sender hung up
                    self.close_connection = True
                    return
                self.send_response(status)
                for name, value in receiver.answer_headers.items():
                    self.send_header(name, value)
                self.send_header("Content-Length", "2")
                self.end_headers()
                self.wfile.write(b"ok")

            def log_message(self, *args):
                pass

        self._server = ThreadingHTTPServer(("127.0.0.1", self.port), Handler)
        # down() closes the port at once instead of joining handlers still dripping a tarpit
        # answer (seconds); they only append to self.requests under the lock.
        self._server.daemon_threads, self._server.block_on_close = True, False
        self.port = self._server.server_address[1]
        threading.Thread(target=self._server.serve_forever, daemon=True).start()

    def down(self) -> None:
        """Close the port: sends are refused until :meth:`up`."""
        self._server.shutdown()
        self._server.server_close()

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}/hooks/fixture?tenant=plant-7"

    def of_job(self, job_id: str) -> list[dict]:
        with self._lock:
            return [r for r in self.requests if json.loads(r["body"])["data"]["id"] == job_id]
