"""``python -m service``: serve the API with uvicorn (``make serve``).

Host, port and every other setting come from :class:`service.core.config.Settings`
(``FIXTURE_HOST``, ``FIXTURE_PORT``, ...); the defaults serve 127.0.0.1:8000 with the data
directory ``./data``.
"""

from __future__ import annotations

import logging

import uvicorn

from .core.config import Settings
from .main import create_app


def main() -> None:
    settings = Settings()
    # uvicorn configures only its own loggers; the service's (dispatcher: job starts, ends,
    # crashes) go to stderr through the root logger at the same level.
    logging.basicConfig(level=settings.log_level.upper().replace("TRACE", "DEBUG"),
                        format="%(levelname)s:     [%(name)s] %(message)s")
    uvicorn.run(
        create_app(settings),
        host=settings.host,
        port=settings.port,
        log_level=settings.log_level,
        # One process: the dispatcher owns the queue (the data directory is locked), and the
        # solver parallelism comes from its worker processes, not from uvicorn workers.
        workers=1,
        # Long ?wait= requests must not hold a shutdown (and the job re-queue) for a minute.
        timeout_graceful_shutdown=5,
    )


if __name__ == "__main__":
    main()
