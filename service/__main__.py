"""``python -m service``: serve the API with uvicorn (``make serve``).

Host, port and every other setting come from :class:`service.core.config.Settings`
(``FIXTURE_HOST``, ``FIXTURE_PORT``, ...); the defaults serve 127.0.0.1:8000 with the data
directory ``./data``.

With no API keys configured the service is open to anyone who can reach it, so it listens on
a loopback address only, unless ``FIXTURE_ALLOW_REMOTE_WITHOUT_KEYS`` says otherwise.
"""

from __future__ import annotations

import ipaddress
import logging
import sys

import uvicorn

from .core.config import Settings
from .core.connections import bounded_protocol
from .core.logs import configure_logging
from .main import create_app

log = logging.getLogger("service")


def is_loopback(host: str) -> bool:
    """Whether ``host`` (an address or a name) only ever means this machine."""
    if host in ("localhost", "localhost.localdomain"):
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


def access_policy(settings: Settings) -> str:
    """What to say at start-up about who may call; raises SystemExit when refused."""
    keys = len(settings.api_key_hashes())
    if keys:
        return f"API keys required on /v1 ({keys} accepted)"
    if is_loopback(settings.host):
        return (f"no API keys configured: anyone on this machine may call; listening on "
                f"loopback {settings.host} only")
    if settings.allow_remote_without_keys:
        return (f"no API keys configured and listening on {settings.host}: anyone who can "
                f"reach this address may call (FIXTURE_ALLOW_REMOTE_WITHOUT_KEYS)")
    raise SystemExit(
        f"refusing to listen on {settings.host} without API keys: set FIXTURE_API_KEYS or "
        f"FIXTURE_API_KEY_FILE, or FIXTURE_ALLOW_REMOTE_WITHOUT_KEYS=true to serve "
        f"unauthenticated on a non-loopback address, or FIXTURE_HOST=127.0.0.1")


def main() -> None:
    try:
        settings = Settings()
    except Exception as exc:  # a bad setting: one clear line, not a traceback
        sys.exit(f"invalid settings: {exc}")
    # uvicorn configures only its own loggers; the service's (dispatcher: job starts, ends,
    # crashes; access log) go to stderr through the root logger, as JSON lines by default.
    log_config = configure_logging(settings.log_level, settings.log_format)
    try:
        policy = access_policy(settings)
    except SystemExit as exc:
        log.error("%s", exc.code)
        raise
    except (OSError, ValueError) as exc:
        log.error("cannot read the API keys: %s", exc)
        sys.exit(f"cannot read the API keys: {exc}")
    log.info("%s", policy)
    uvicorn.run(
        create_app(settings),
        host=settings.host,
        port=settings.port,
        log_level=settings.log_level,
        log_config=log_config,
        access_log=False,  # service.access writes one JSON line per request instead
        # One process: the dispatcher owns the queue (the data directory is locked), and the
        # solver parallelism comes from its worker processes, not from uvicorn workers.
        workers=1,
        # Long ?wait= requests must not hold a shutdown (and the job re-queue) for a minute.
        timeout_graceful_shutdown=5,
        # Slow or silent clients cannot hold descriptors (see service.core.connections).
        http=bounded_protocol(settings.connection_idle_s, settings.header_timeout_s,
                              settings.max_connections),
        # X-Forwarded-* only from the proxies named in the settings (uvicorn would otherwise
        # believe any client on loopback, which is every client behind a local proxy).
        proxy_headers=bool(settings.trusted_proxies),
        forwarded_allow_ips=",".join(settings.trusted_proxies) or None,
    )


if __name__ == "__main__":
    main()
