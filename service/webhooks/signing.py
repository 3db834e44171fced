"""Webhook secrets and signatures, the Standard Webhooks way (standardwebhooks.com).

A delivery carries three headers: ``webhook-id`` (the same on every retry, so a receiver
can drop duplicates), ``webhook-timestamp`` (Unix seconds of this attempt) and
``webhook-signature: v1,<base64 HMAC-SHA256 of "{id}.{timestamp}.{body}">``, keyed with the
tenant's secret. A secret is written ``whsec_<base64 of the key bytes>``; the key is the
decoded bytes.

Secrets:

- The server secret is the ``webhook_secret`` setting, or, when that is empty, a random one
  made on first start and kept in ``<data_dir>/webhook-secret`` (mode 0600). Without API keys
  it signs every delivery.
- With API keys, each tenant (owner id) has its own secret, derived from the server secret:
  ``HMAC-SHA256(server key, "fixture-service webhook secret v1:" + owner)``. A tenant reads
  it with ``GET /v1/webhooks/secret`` using its key; nothing else is stored, and changing the
  server secret rotates every tenant's.
"""

from __future__ import annotations

import base64
import hashlib
import hmac
import os
import secrets
from pathlib import Path

__all__ = ["SECRET_PREFIX", "decode_secret", "load_server_secret", "sign", "tenant_secret"]

SECRET_PREFIX = "whsec_"
_DERIVE = b"fixture-service webhook secret v1:"


def decode_secret(secret: str) -> bytes:
    """The key bytes of a ``whsec_<base64>`` secret; raises ``ValueError`` when malformed."""
    if not secret.startswith(SECRET_PREFIX):
        raise ValueError(f"a webhook secret starts with {SECRET_PREFIX!r}")
    try:
        key = base64.b64decode(secret[len(SECRET_PREFIX):], validate=True)
    except ValueError:
        raise ValueError("a webhook secret is whsec_ followed by base64") from None
    if not 24 <= len(key) <= 64:
        raise ValueError(f"a webhook secret's key has 24 to 64 bytes, not {len(key)}")
    return key


def new_secret() -> str:
    return SECRET_PREFIX + base64.b64encode(secrets.token_bytes(32)).decode()


def load_server_secret(configured: str, data_dir: Path) -> str:
    """The server secret: ``configured`` when set, else the data folder's (made if missing).

    Created with ``O_EXCL`` under a temporary name and linked into place, so that replicas
    starting together on one shared data folder end up with the same secret.
    """
    if configured:
        decode_secret(configured)
        return configured
    path = Path(data_dir) / "webhook-secret"
    if not path.exists():
        tmp = path.with_name(f".webhook-secret.{os.getpid()}.{secrets.token_hex(4)}")
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
        try:
            os.write(fd, (new_secret() + "\n").encode())
            os.fsync(fd)
        finally:
            os.close(fd)
        try:
            os.link(tmp, path)  # fails if another process made it first: theirs wins
        except FileExistsError:
            pass
        finally:
            tmp.unlink()
    secret = path.read_text().strip()
    decode_secret(secret)
    return secret


def tenant_secret(server_secret: str, owner: str) -> str:
    """The secret that signs ``owner``'s deliveries (``''``, no keys: the server secret)."""
    if not owner:
        return server_secret
    key = hmac.new(decode_secret(server_secret), _DERIVE + owner.encode(), hashlib.sha256)
    return SECRET_PREFIX + base64.b64encode(key.digest()).decode()


def sign(secret: str, msg_id: str, timestamp: int, body: bytes) -> str:
    """The ``webhook-signature`` header value for one attempt."""
    signed = f"{msg_id}.{timestamp}.".encode() + body
    mac = hmac.new(decode_secret(secret), signed, hashlib.sha256).digest()
    return "v1," + base64.b64encode(mac).decode()
