"""Structured logs: one JSON object per line, with the request id of the request being served.

:func:`configure_logging` sets up the root logger (the service's own loggers) and uvicorn's
loggers alike. Every record carries ``time``, ``level``, ``logger`` and ``message``, plus
``request_id`` when it was written while serving a request, plus any ``extra`` fields (the
access log's method, path, status, duration and owner). API keys never reach a log record:
the only caller identity logged is the owner id, a prefix of the key's SHA-256.
"""

from __future__ import annotations

import json
import logging
import time

from .security import current_request_id

__all__ = ["JsonFormatter", "configure_logging", "log_worker_exception"]

_RESERVED = set(vars(logging.LogRecord("", 0, "", 0, "", None, None))) | {"message", "asctime",
                                                                          "color_message"}


class JsonFormatter(logging.Formatter):
    """``{"time", "level", "logger", "message", "request_id"?, ...extra, "exc"?}``."""

    def format(self, record: logging.LogRecord) -> str:
        out = {
            "time": time.strftime("%Y-%m-%dT%H:%M:%S", time.gmtime(record.created))
            + f".{int(record.msecs):03d}Z",
            "level": record.levelname.lower(),
            "logger": record.name,
            "message": record.getMessage(),
        }
        request_id = getattr(record, "request_id", None) or current_request_id()
        if request_id:
            out["request_id"] = request_id
        for key, value in vars(record).items():
            if key not in _RESERVED and key not in out and not key.startswith("_"):
                out[key] = value
        if record.exc_info:
            out["exc"] = self.formatException(record.exc_info)
        return json.dumps(out, default=str, separators=(",", ":"))


def configure_logging(level: str, fmt: str) -> dict:
    """Configure the root logger; returns a uvicorn ``log_config`` that matches it."""
    level = level.upper().replace("TRACE", "DEBUG")
    handler = logging.StreamHandler()
    if fmt == "json":
        handler.setFormatter(JsonFormatter())
    else:
        handler.setFormatter(logging.Formatter("%(levelname)s:     [%(name)s] %(message)s"))
    root = logging.getLogger()
    root.handlers[:] = [handler]
    root.setLevel(level)
    # uvicorn's loggers propagate to the root handler; its own access log is replaced by the
    # service's (service.access), which knows the request id and the owner.
    return {
        "version": 1,
        "disable_existing_loggers": False,
        "loggers": {
            "uvicorn": {"level": level, "handlers": [], "propagate": True},
            "uvicorn.error": {"level": level, "handlers": [], "propagate": True},
            "uvicorn.access": {"level": "WARNING", "handlers": [], "propagate": False},
        },
    }


def log_worker_exception(message: str, **fields) -> None:
    """Write the exception being handled as one JSON line on stderr, from a worker process.

    Worker processes (local or Dask) do not run :func:`configure_logging`; their stderr is
    the server's (or the Dask worker's) log, so a plain traceback there would be the one
    multi-line record among JSON lines. Call it inside an ``except`` block.
    """
    import sys

    record = logging.LogRecord("service.worker", logging.ERROR, __file__, 0, message, None,
                               sys.exc_info())
    for key, value in fields.items():
        setattr(record, key, value)
    sys.stderr.write(JsonFormatter().format(record) + "\n")
    sys.stderr.flush()
