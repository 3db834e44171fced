"""``python -m tests.service_support.faulty``: the real service, with a fault on request.

Every route's endpoint is wrapped before the app is built: a request that carries
``X-Inject-Fault: 1`` makes the endpoint raise :class:`InjectedFault` instead of running.
Everything else (settings, uvicorn, middleware, the problem handler, logging) is exactly
``python -m service``. The tests use it to check what a client and the log see when any
route fails unexpectedly, without a real bug to trigger it.
"""

from __future__ import annotations

import contextvars
import functools
import inspect

from fastapi import APIRouter

FAULT_HEADER = b"x-inject-fault"
_fault = contextvars.ContextVar("inject_fault", default=False)


class InjectedFault(RuntimeError):
    """The exception an endpoint raises when the request asks for it."""


def _faulty(path: str, endpoint):
    if inspect.iscoroutinefunction(endpoint):
        @functools.wraps(endpoint)
        async def wrapped(*args, **kwargs):
            if _fault.get():
                raise InjectedFault(f"fault injected into {path}")
            return await endpoint(*args, **kwargs)
    else:
        @functools.wraps(endpoint)
        def wrapped(*args, **kwargs):
            if _fault.get():
                raise InjectedFault(f"fault injected into {path}")
            return endpoint(*args, **kwargs)
    return wrapped


_add_api_route = APIRouter.add_api_route


def _add_faulty_route(self, path, endpoint, **kwargs):
    return _add_api_route(self, path, _faulty(path, endpoint), **kwargs)


class _FaultSwitch:
    """Outermost ASGI layer: turns the fault on for requests with the header."""

    def __init__(self, app):
        self.app = app

    def __getattr__(self, name):  # uvicorn and the lifespan see the real app's attributes
        return getattr(self.app, name)

    async def __call__(self, scope, receive, send):
        if scope["type"] == "http":
            _fault.set(any(k == FAULT_HEADER and v == b"1" for k, v in scope["headers"]))
        await self.app(scope, receive, send)


def main() -> None:
    APIRouter.add_api_route = _add_faulty_route  # before any route module is imported
    import service.__main__ as entry
    from service.main import create_app

    entry.create_app = lambda settings: _FaultSwitch(create_app(settings))
    entry.main()


if __name__ == "__main__":
    main()
