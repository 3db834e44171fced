"""pytest fixtures for the service tests, made per test module.

A module binds them with ``service = service_fixture()`` and ``client = client_fixture()``
(importing fixture functions instead would trip the linter's redefinition check on every
test argument). The server fixture is module-scoped: each test module gets its own server
process and data directory, so modules cannot disturb each other's queues.
"""

from __future__ import annotations

import pytest

from .server import ServiceProcess


def service_fixture(**settings):
    """A module-scoped fixture: a running service (two workers by default), fresh data."""

    @pytest.fixture(scope="module")
    def service(tmp_path_factory):
        proc = ServiceProcess(tmp_path_factory.mktemp("service") / "data", **settings).start()
        yield proc
        proc.stop()

    return service


def client_fixture():
    """A function-scoped ``httpx.Client`` on the module's ``service``."""

    @pytest.fixture
    def client(service):
        with service.client() as c:
            yield c

    return client


def server_factory_fixture():
    """A function-scoped factory: ``server(data_dir=None, **settings)`` starts a service.

    Each call gets its own data directory unless one is given (to restart on the same data);
    every service started is stopped at the end of the test.
    """

    @pytest.fixture
    def server(tmp_path):
        started: list[ServiceProcess] = []

        def start(data_dir=None, **settings) -> ServiceProcess:
            proc = ServiceProcess(data_dir or tmp_path / f"data{len(started)}",
                                  **settings).start()
            started.append(proc)
            return proc

        yield start
        for proc in started:
            proc.stop()

    return server
