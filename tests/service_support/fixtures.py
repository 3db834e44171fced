"""pytest fixtures for the service tests; test modules import the ones they use.

Fixtures here are module-scoped: each test module gets its own server process and data
directory, so modules cannot disturb each other's queues.
"""

from __future__ import annotations

import pytest

from .server import ServiceProcess


@pytest.fixture(scope="module")
def service(tmp_path_factory):
    """A running service with two workers and a fresh data directory."""
    proc = ServiceProcess(tmp_path_factory.mktemp("service") / "data", workers=2).start()
    yield proc
    proc.stop()


@pytest.fixture
def client(service):
    with service.client() as c:
        yield c
