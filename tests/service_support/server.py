"""A real service process for end-to-end tests: ``python -m service`` on a free loopback port.

Settings go in through ``FIXTURE_*`` environment variables, exactly as an operator would set
them; the data directory is a temporary folder, so every process starts from nothing unless
a test restarts one on the same folder on purpose.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import httpx

from .timing import scaled

REPO = Path(__file__).resolve().parents[2]

#: Generous bounds on waits; they only stop a hung test, they measure nothing.
START_TIMEOUT_S = 90.0


def pid_gone(pid: int) -> bool:
    """Whether no process has this pid any more (a worker that was stopped, or exited)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    return False


def kill_group(pgid: int) -> None:
    """SIGKILL every process left in the process group ``pgid`` (a leader started by a test
    with ``start_new_session=True``; the group is gone once its last member is)."""
    try:
        os.killpg(pgid, signal.SIGKILL)
    except (ProcessLookupError, PermissionError):
        pass  # nothing left


def free_port() -> int:
    """A loopback port that was free a moment ago (the server binds it next)."""
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


class ServiceProcess:
    """One ``python -m service`` subprocess.

    Parameters
    ----------
    data_dir : Path
    module : str
        The module run with ``python -m`` (``tests.service_support.faulty`` for the
        fault-injecting build).
    **settings
        Service settings, e.g. ``workers=1`` becomes ``FIXTURE_WORKERS=1``.
    """

    def __init__(self, data_dir: Path, module: str = "service", **settings):
        self.data_dir = Path(data_dir)
        self.module = module
        self.settings = {"workers": 2, "log_level": "info", **settings}
        self.port: int | None = None
        self.proc: subprocess.Popen | None = None
        self.log_path = self.data_dir.parent / f"{self.data_dir.name}-server.log"
        self._log = None
        #: Every process group this object started (start() may be called again to restart).
        self._groups: list[int] = []

    @property
    def base_url(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    def start(self) -> ServiceProcess:
        env = dict(os.environ)
        env.update({f"FIXTURE_{k.upper()}": str(v) for k, v in self.settings.items()})
        env["FIXTURE_DATA_DIR"] = str(self.data_dir)
        env["FIXTURE_HOST"] = "127.0.0.1"
        for attempt in range(3):
            self.port = free_port()
            env["FIXTURE_PORT"] = str(self.port)
            self._log = open(self.log_path, "ab")
            # Its own process group (as a service manager's cgroup): stop() can end whatever
            # the service left behind (kill_group).
            self.proc = subprocess.Popen(
                [sys.executable, "-m", self.module], cwd=REPO, env=env,
                stdout=self._log, stderr=subprocess.STDOUT, start_new_session=True,
            )
            self._groups.append(self.proc.pid)
            if self._wait_healthy():
                return self
            self.stop()
            if attempt == 2:
                raise RuntimeError(f"the service did not start; log:\n{self.log_text()}")
        return self

    def _wait_healthy(self) -> bool:
        deadline = time.monotonic() + scaled(START_TIMEOUT_S)
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                return False  # e.g. the port was taken meanwhile: try another
            try:
                if httpx.get(self.base_url + "/healthz", timeout=2).status_code == 200:
                    return True
            except httpx.TransportError:
                pass
            time.sleep(0.1)
        return False

    def client(self, **kwargs) -> httpx.Client:
        # The read bound stretches with the machine like every wait (a busy CI machine made
        # an upload outlast a fixed 60 s: RELIABILITY.md, "Suite cost and load").
        return httpx.Client(base_url=self.base_url, timeout=kwargs.pop("timeout", scaled(60)),
                            **kwargs)

    def stop(self) -> None:
        """Graceful stop (SIGTERM), as an operator's service manager would do.

        Then, once the service has exited (or was killed by :meth:`kill9` earlier), the
        processes it left in its group are killed, as a service manager ends a unit's
        cgroup. A SIGKILLed service can leave a worker forked from its forkserver blocked
        for good, and that worker keeps the forkserver (numpy, scipy, numba loaded: about
        0.5 GB between them) alive: a run of the suite left 8 to 9 such pairs behind.
        """
        if self.proc is not None and self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(30)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(10)
        self.kill_group()
        self._close_log()

    def kill_group(self) -> None:
        """SIGKILL what is left of the process groups of every service this object started
        (once the current one has exited; earlier ones were stopped or killed before it
        was started again)."""
        if self.proc is not None and self.proc.poll() is not None:
            for pgid in self._groups:
                kill_group(pgid)
            self._groups.clear()

    def kill9(self) -> None:
        """SIGKILL: no shutdown code runs, as in a crash or an OOM kill."""
        self.proc.send_signal(signal.SIGKILL)
        self.proc.wait(10)
        self._close_log()

    def _close_log(self) -> None:
        if self._log is not None:
            self._log.close()
            self._log = None

    def log_text(self) -> str:
        try:
            return self.log_path.read_text(errors="replace")
        except FileNotFoundError:
            return ""
