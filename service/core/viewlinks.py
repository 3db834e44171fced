"""Shareable view links: signed, expiring tokens that open one job's view without an API key.

A token is ``<payload>.<signature>``, both base64url without padding:

- the payload is ``v1:<job id>:<expiry, Unix seconds>:<owner>`` (the owner is the key's
  16-hex-digit id, empty when no keys are configured);
- the signature is HMAC-SHA256 of the payload text under the server's view secret.

The token therefore binds the job, the expiry and the tenant: the middleware accepts it only
on the read-only routes of *that* job (its view page, its JSON, its events and its
downloads), and only until it expires. Nothing is stored per token, so a link cannot be
revoked alone: rotating the secret (the ``view_secret`` setting, or deleting the generated
``view-secret`` file in the data folder and restarting) revokes every link at once. During a
rotation the old secret may be kept as ``view_secret_previous``: links signed with it keep
working until it is removed.
"""

from __future__ import annotations

import base64
import hashlib
import hmac
import os
import re
import secrets
import time
from pathlib import Path

__all__ = ["TokenRefused", "ViewSigner", "VIEW_PATH", "VIEW_POST", "load_secret"]

#: The read-only routes a token opens: ``/v1/jobs/{id}`` and these children of it.
VIEW_PATH = re.compile(
    r"^/v1/jobs/(?P<job>[^/:]+)(?:/(?P<child>view|events|result|result\.glb|result\.ply|"
    r"regions\.csv|source-faces\.csv|contact-mesh\.stl|contact-mesh\.ply|regions|"
    r"regions/[^/]+|regions/[^/]+/regions\.csv))?/?$")
#: The one write a view token allows: the page's alpha slider (regions at a new alpha of the
#: same fixture, no search; the sets kept per job are bounded).
VIEW_POST = re.compile(r"^/v1/jobs/(?P<job>[^/:]+)/regions/?$")

_SECRET_FILE = "view-secret"


class TokenRefused(Exception):
    """A presented token that opens nothing here: ``status`` 401 (bad, expired) or 403."""

    def __init__(self, status: int, code: str, detail: str):
        super().__init__(detail)
        self.status, self.code, self.detail = status, code, detail


def _b64(data: bytes) -> str:
    return base64.urlsafe_b64encode(data).decode().rstrip("=")


def _unb64(text: str) -> bytes:
    return base64.urlsafe_b64decode(text + "=" * (-len(text) % 4))


def load_secret(configured: str, data_dir: Path) -> bytes:
    """The view secret: ``configured`` when set, else the data folder's generated one.

    The generated secret (32 random bytes, hex) is created once with ``O_EXCL``, so API
    replicas sharing one data folder agree on it; a replica that loses the race reads the
    winner's file.
    """
    if configured:
        return configured.encode()
    path = Path(data_dir) / _SECRET_FILE
    try:
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    except FileExistsError:
        for _ in range(50):  # the creator may not have written it yet
            text = path.read_text().strip()
            if text:
                return text.encode()
            time.sleep(0.01)
        raise RuntimeError(f"{path} is empty: delete it to have a new view secret made") from None
    with os.fdopen(fd, "w") as fh:
        fh.write(secrets.token_hex(32) + "\n")
        fh.flush()
        os.fsync(fh.fileno())
    return path.read_text().strip().encode()


class ViewSigner:
    """Signs and checks view tokens.

    Parameters
    ----------
    secret : bytes
        The current secret: new tokens are signed with it.
    ttl_s : float
        Lifetime of a new token, seconds.
    previous : bytes, optional
        A former secret whose tokens are still accepted (a rotation in progress).
    """

    def __init__(self, secret: bytes, ttl_s: float, previous: bytes | None = None):
        if not secret:
            raise ValueError("the view secret is empty")
        self._keys = [secret] + ([previous] if previous else [])
        self.ttl_s = ttl_s

    def _sign(self, key: bytes, payload: bytes) -> bytes:
        return hmac.new(key, payload, hashlib.sha256).digest()

    def token(self, job_id: str, owner: str, now: float | None = None) -> str:
        """A token for ``job_id`` of ``owner``, valid for ``ttl_s`` from ``now``."""
        expires = int((time.time() if now is None else now) + self.ttl_s)
        payload = f"v1:{job_id}:{expires}:{owner}".encode()
        return f"{_b64(payload)}.{_b64(self._sign(self._keys[0], payload))}"

    def check(self, token: str, job_id: str, now: float | None = None) -> str:
        """The owner the token speaks for on ``job_id``; raises :class:`TokenRefused`.

        The signature is checked first (against every accepted secret, in constant time),
        so that nothing of an unsigned payload is believed: a tampered or foreign token is
        401 ``invalid-token``, a genuine one past its expiry 401 ``token-expired``, and a
        genuine one for another job 403 ``token-wrong-job``.
        """
        try:
            head, _, sig = token.partition(".")
            payload, signature = _unb64(head), _unb64(sig)
        except (ValueError, UnicodeError):
            payload, signature = b"", b""
        good = False
        for key in self._keys:  # every secret is tried: no early exit
            good |= bool(payload) and hmac.compare_digest(self._sign(key, payload), signature)
        fields = payload.decode("utf-8", "replace").split(":") if good else []
        if len(fields) != 4 or fields[0] != "v1" or not fields[2].isdigit():
            raise TokenRefused(401, "invalid-token",
                               "the view token is not valid: it was altered, or signed with "
                               "a secret this service no longer accepts (links are revoked by "
                               "rotating the view secret)")
        _, token_job, expires, owner = fields
        if int(expires) <= (time.time() if now is None else now):
            raise TokenRefused(401, "token-expired",
                               f"the view token expired at {int(expires)} (Unix time): ask "
                               f"for a new view_url (GET /v1/jobs/{token_job} with a key)")
        if token_job != job_id:
            raise TokenRefused(403, "token-wrong-job",
                               f"this view token opens job {token_job}, not job {job_id}")
        return owner

