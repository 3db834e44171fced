"""The webhook sender: a thread of the API process that posts the outbox's deliveries.

The deliveries are rows of ``webhook_deliveries``, written by the job store in the very
transaction that ends a job (:meth:`service.jobs.JobQueue.finish`, ``cancel``,
``recover``). The sender takes each due ``pending`` row, posts its payload signed
(:mod:`.signing`) and records the outcome on the row:

- a 2xx answer: ``delivered``, never sent again;
- anything else (another status, a redirect, which is never followed, a refused or timed
  out connection, a URL the allow-list no longer admits): tried again after an exponential
  back-off with jitter, ``webhook_backoff_s * 2**(n-1)`` capped at ``webhook_backoff_max_s``
  and scaled by a random factor in [0.5, 1]; after ``webhook_max_attempts`` sends it is
  ``failed``.

Delivery is at least once: a process killed after the receiver answered but before the row
was updated sends it again after its restart, with the same ``webhook-id``. Each send first
*claims* its row (one more attempt, ``next_attempt_at`` pushed past the send's timeout) with
a conditional update, so two replicas never send a row at once, and a claim that a killed
process left is taken again once that time has passed.
"""

from __future__ import annotations

import http.client
import json
import logging
import random
import socket
import ssl
import threading
import time
from concurrent.futures import ThreadPoolExecutor

from . import outbox
from .signing import sign, tenant_secret
from .targets import AllowList, Target, TargetRefused

__all__ = ["WebhookSender", "backoff_s", "post"]

log = logging.getLogger("service.webhooks")

#: Bytes of a receiver's answer read (and ignored) before the connection is closed.
_READ_MAX = 64 * 1024
#: A claim outlives the send's timeout by this much (connect, then the answer).
_CLAIM_MARGIN_S = 5.0
#: Least time between two log lines about one failing stretch of rounds (a store outage).
_FAILURE_LOG_S = 10.0
USER_AGENT = "fixture-service-webhooks/1"


def backoff_s(attempt: int, base: float, cap: float, rand=random.random) -> float:
    """The wait after failed send ``attempt`` (1, 2, ...): exponential, capped, jittered."""
    return min(cap, base * 2 ** (attempt - 1)) * (0.5 + 0.5 * rand())


class _PinnedHTTP(http.client.HTTPConnection):
    """Connects to one checked address; ``Host`` stays the URL's host."""

    def __init__(self, host, port, address, timeout):
        super().__init__(host, port, timeout=timeout)
        self._address = address

    def connect(self):
        self.sock = socket.create_connection((self._address, self.port), self.timeout)


class _PinnedHTTPS(http.client.HTTPSConnection):
    """As :class:`_PinnedHTTP`, with TLS verified against the URL's host name."""

    def __init__(self, host, port, address, timeout):
        super().__init__(host, port, timeout=timeout, context=ssl.create_default_context())
        self._address = address

    def connect(self):
        sock = socket.create_connection((self._address, self.port), self.timeout)
        self.sock = self._context.wrap_socket(sock, server_hostname=self.host)


class _Deadline:
    """Cuts a connection off when its time is up, whatever it is waiting for.

    Socket timeouts bound each wait, not the whole exchange: a receiver that drips its
    answer a byte at a time would hold a sender (and outlive the claim) indefinitely.
    """

    def __init__(self, conn: http.client.HTTPConnection, seconds: float):
        self.conn = conn
        self.fired = False
        self._timer = threading.Timer(seconds, self._fire)
        self._timer.daemon = True
        self._timer.start()

    def _fire(self) -> None:
        self.fired = True
        sock = self.conn.sock
        if sock is not None:
            try:
                sock.shutdown(socket.SHUT_RDWR)  # wakes the blocked read with an error
            except OSError:
                pass

    def cancel(self) -> None:
        self._timer.cancel()


def post(target: Target, body: bytes, headers: dict, timeout: float) -> int:
    """POST ``body`` to ``target`` (its first reachable checked address); the status code.

    The whole exchange (connect, send, the answer's head and up to 64 KiB of its body) must
    end within ``timeout`` seconds. Raises ``OSError`` (``TimeoutError`` past the deadline)
    when no complete answer came.
    """
    deadline = time.monotonic() + timeout
    last: Exception = TimeoutError(f"no answer within {timeout:g} s")
    for address in target.addresses:
        remaining = deadline - time.monotonic()
        if remaining <= 0:
            break
        cls = _PinnedHTTPS if target.scheme == "https" else _PinnedHTTP
        conn = cls(target.host, target.port, address, remaining)
        watchdog = _Deadline(conn, remaining)
        try:
            conn.request("POST", target.path, body=body, headers=headers)
            response = conn.getresponse()
            response.read(_READ_MAX)
            if watchdog.fired:
                raise TimeoutError  # cut off: what was read may be short
            return response.status
        except (OSError, http.client.HTTPException) as exc:
            last = (TimeoutError(f"no complete answer within {timeout:g} s")
                    if watchdog.fired or isinstance(exc, TimeoutError) else exc)
            if not isinstance(exc, ConnectionRefusedError | socket.gaierror):
                break  # it was reached (or timed out): do not post twice on one attempt
        finally:
            watchdog.cancel()
            conn.close()
    raise last if isinstance(last, OSError) else OSError(str(last))


class WebhookSender:
    """Posts due deliveries from the job store, in a thread of its own.

    Parameters
    ----------
    settings : Settings
        ``webhook_*`` settings.
    db : Database or PostgresDatabase
    server_secret : str
        ``whsec_...``; tenants' secrets derive from it (:func:`.signing.tenant_secret`).
    metrics : ServiceMetrics, optional
    """

    def __init__(self, settings, db, server_secret: str, metrics=None):
        self.settings = settings
        self.db = db
        self.server_secret = server_secret
        self.allow = AllowList.parse(settings.webhook_allow)
        self.metrics = metrics
        self._wake = threading.Event()
        self._stopping = threading.Event()
        self._inflight: set[str] = set()
        self._lock = threading.Lock()
        self._pool = ThreadPoolExecutor(max(1, settings.webhook_concurrency),
                                        thread_name_prefix="webhook-send")
        self._thread: threading.Thread | None = None

    # -- life cycle -------------------------------------------------------------------------
    def start(self) -> None:
        """Start the loop; it resumes every pending delivery left by a previous run."""
        self._thread = threading.Thread(target=self._loop, name="webhook-sender", daemon=True)
        self._thread.start()

    def wake(self) -> None:
        self._wake.set()

    def stop(self, timeout: float = 10.0) -> None:
        self._stopping.set()
        self._wake.set()
        if self._thread is not None:
            self._thread.join(timeout)
        self._pool.shutdown(wait=True, cancel_futures=True)

    @property
    def alive(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    # -- the loop ---------------------------------------------------------------------------
    def _loop(self) -> None:
        next_log = 0.0
        while not self._stopping.is_set():
            # Cleared before the round: a wake-up during it makes the wait below return.
            self._wake.clear()
            try:
                wait = self._round()
            except Exception:  # a store outage, a bug: the loop must outlive it
                # One traceback now and then, not one a poll, while the store is down.
                if time.monotonic() >= next_log:
                    next_log = time.monotonic() + _FAILURE_LOG_S
                    log.exception("webhook sender round failed (retrying)")
                wait = self.settings.webhook_poll_s
            self._wake.wait(wait)

    def _round(self) -> float:
        """Hand due deliveries to the free senders; the seconds until the next is due.

        Only as many are claimed as there are free senders, so that a claim is not left
        waiting in the pool while its time runs out (another replica would take it again).
        """
        now = time.time()
        with self._lock:
            busy = set(self._inflight)
        free = self.settings.webhook_concurrency - len(busy)
        rows = [] if free <= 0 else outbox.due(self.db.connect(), now, free + len(busy))
        for row in rows:
            if free <= 0 or self._stopping.is_set():
                break
            if row["id"] in busy:
                continue
            until = now + self.settings.webhook_timeout_s + _CLAIM_MARGIN_S
            if not outbox.claim(self.db, row["id"], row["attempts"], until):
                continue  # another replica took it
            with self._lock:
                self._inflight.add(row["id"])
            free -= 1
            self._pool.submit(self._send, row["id"])
        poll = self.settings.webhook_poll_s
        if free <= 0:
            return poll  # every sender busy: each one wakes the loop when it is done
        nxt = outbox.next_due(self.db.connect())
        return poll if nxt is None else max(0.05, min(poll, nxt - time.time()))

    def _send(self, delivery_id: str) -> None:
        try:
            self._send_one(delivery_id)
        except Exception:
            log.exception("webhook %s: sending failed unexpectedly", delivery_id)
        finally:
            with self._lock:
                self._inflight.discard(delivery_id)
            self._wake.set()

    def _send_one(self, delivery_id: str) -> None:
        row = outbox.to_send(self.db.connect(), delivery_id)
        if row is None:
            return
        body = (row["payload"] or json.dumps({"type": row["event"], "data": {
            "id": row["job_id"]}})).encode()
        code, error = None, None
        try:
            target = self.allow.check(row["url"])  # again: settings and DNS may have moved
            timestamp = int(time.time())
            headers = {
                "Content-Type": "application/json",
                "User-Agent": USER_AGENT,
                "webhook-id": row["id"],
                "webhook-timestamp": str(timestamp),
                "webhook-signature": sign(tenant_secret(self.server_secret, row["owner"]),
                                          row["id"], timestamp, body),
            }
            code = post(target, body, headers, self.settings.webhook_timeout_s)
            if not 200 <= code < 300:
                error = (f"HTTP {code}: redirects are not followed" if 300 <= code < 400
                         else f"HTTP {code}")
        except TargetRefused as exc:
            error = f"refused ({exc.rule}): {exc}"
        except OSError as exc:
            error = f"{type(exc).__name__}: {exc}"[:500]
        self._record(row, code, error)

    def _record(self, row, code: int | None, error: str | None) -> None:
        attempt = row["attempts"]
        now = time.time()
        s = self.settings
        if error is None:
            status, next_at, delivered_at = "delivered", None, now
        elif attempt >= s.webhook_max_attempts:
            status, next_at, delivered_at = "failed", None, None
        else:
            status, delivered_at = "pending", None
            next_at = now + backoff_s(attempt, s.webhook_backoff_s, s.webhook_backoff_max_s)
        outbox.record(self.db, row["id"], attempt, status, next_at, code, error, delivered_at)
        if self.metrics is not None:
            outcome = "delivered" if error is None else "failed"
            self.metrics.webhook_sends.labels(outcome=outcome).inc()
        level = logging.INFO if error is None or status == "pending" else logging.WARNING
        log.log(level, "webhook %s for job %s (%s) attempt %d: %s", row["id"], row["job_id"],
                row["event"], attempt, "delivered" if error is None else
                f"{error}; " + ("given up" if status == "failed" else "will retry"))
