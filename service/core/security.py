"""Who is calling: API keys, the owner of each request, per-key rate limits, request ids.

Keys are never stored or logged: the service keeps the SHA-256 digest of each accepted key,
and a presented key is hashed and compared with every digest using
:func:`hmac.compare_digest` (constant time, and over fixed-length digests, so neither the
length nor a prefix of a key leaks through timing). A caller is identified by the digest's
first 16 hex digits (``owner``), which is what the database stores and the log prints.

The owner of the request being served is put in the request's scope by
:class:`service.api.middleware.RequestContextMiddleware` (read with
:func:`service.api.deps.owner_of`), and every tenant-facing mesh and job store call takes it
as a required argument: there is no ambient "everyone" that a forgotten argument could
silently mean. ``""`` is the one anonymous owner when no keys are configured.
"""

from __future__ import annotations

import hashlib
import hmac
import math
import re
import threading
import time
import uuid
from contextvars import ContextVar

__all__ = [
    "KeyRing", "TokenBucketLimiter", "current_request_id", "request_id_var", "sane_request_id",
]

request_id_var: ContextVar[str | None] = ContextVar("fixture_request_id", default=None)

#: Incoming X-Request-ID values accepted as they are (anything else gets a fresh id).
_REQUEST_ID = re.compile(r"^[A-Za-z0-9._:@/+=-]{1,128}$")


def current_request_id() -> str | None:
    return request_id_var.get()


def sane_request_id(value: str | None) -> str:
    """The client's ``X-Request-ID`` when it is short and plain, else a new UUID."""
    if value and _REQUEST_ID.match(value):
        return value
    return uuid.uuid4().hex


class KeyRing:
    """The accepted keys, as SHA-256 digests.

    Parameters
    ----------
    hashes : iterable of str
        Lower-case hex digests.
    """

    def __init__(self, hashes):
        self._digests = [bytes.fromhex(h) for h in sorted(hashes)]

    @property
    def enabled(self) -> bool:
        return bool(self._digests)

    def owner_of(self, key: str) -> str | None:
        """The owner id of ``key``, or ``None`` when it is not an accepted key."""
        digest = hashlib.sha256(key.encode("utf-8", "surrogateescape")).digest()
        match = None
        for known in self._digests:  # every digest is compared: no early exit
            if hmac.compare_digest(digest, known):
                match = known
        return None if match is None else match.hex()[:16]


def presented_key(headers) -> str | None:
    """The key in ``Authorization: Bearer`` or ``X-API-Key`` (the first one given)."""
    auth = headers.get("authorization")
    if auth:
        scheme, _, value = auth.partition(" ")
        if scheme.lower() == "bearer" and value.strip():
            return value.strip()
    key = headers.get("x-api-key")
    return key.strip() if key and key.strip() else None


class TokenBucketLimiter:
    """One token bucket per caller: ``rate`` tokens a second, at most ``burst`` saved up.

    Parameters
    ----------
    rate : float
        Refill, tokens per second (``0``: no limit).
    burst : int
        Bucket size: requests a caller may send at once after being idle.
    """

    #: Buckets idle this long are full again anyway and are forgotten.
    _IDLE_S = 600.0

    def __init__(self, rate: float, burst: int):
        self.rate = rate
        self.burst = float(burst)
        self._buckets: dict[str, tuple[float, float]] = {}
        self._lock = threading.Lock()
        self._last_sweep = time.monotonic()

    @property
    def enabled(self) -> bool:
        return self.rate > 0

    def take(self, caller: str) -> float:
        """Spend one token of ``caller``; returns 0 when allowed, else seconds to wait."""
        if not self.enabled:
            return 0.0
        now = time.monotonic()
        with self._lock:
            tokens, last = self._buckets.get(caller, (self.burst, now))
            tokens = min(self.burst, tokens + (now - last) * self.rate)
            if tokens >= 1.0:
                self._buckets[caller] = (tokens - 1.0, now)
                wait = 0.0
            else:
                self._buckets[caller] = (tokens, now)
                wait = (1.0 - tokens) / self.rate
            if now - self._last_sweep > self._IDLE_S:
                self._last_sweep = now
                self._buckets = {k: v for k, v in self._buckets.items()
                                 if now - v[1] < self._IDLE_S}
        return wait

    @staticmethod
    def retry_after(wait: float) -> str:
        """``Retry-After`` value: whole seconds, at least 1."""
        return str(max(1, math.ceil(wait)))
