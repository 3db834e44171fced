"""Real parts for the scale-out tests and bench: a PostgreSQL server and a Dask cluster.

PostgreSQL comes from Debian's ``postgresql`` package (``/usr/lib/postgresql/*/bin``): a new
cluster in a temporary directory, on a free loopback port, run by the ``postgres`` user when
we are root (the server refuses to run as root). The Dask scheduler and workers are the
``distributed`` command-line programs of this interpreter, on loopback, without dashboards.
"""

from __future__ import annotations

import glob
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from .server import REPO, free_port, kill_group
from .timing import scaled

__all__ = ["DaskCluster", "PostgresServer", "postgres_unavailable"]


def _pg_bin() -> Path | None:
    found = sorted(glob.glob("/usr/lib/postgresql/*/bin/initdb"),
                   key=lambda p: int(Path(p).parts[-3]) if Path(p).parts[-3].isdigit() else 0)
    return Path(found[-1]).parent if found else None


def postgres_unavailable() -> str | None:
    """Why a PostgreSQL server cannot be started here, or ``None`` when it can."""
    if _pg_bin() is None:
        return ("Debian's postgresql package is not installed (/usr/lib/postgresql/*/bin/initdb"
                " missing; `make test` installs it as root with apt-get)")
    if os.geteuid() == 0:
        if shutil.which("runuser") is None:
            return "running as root without runuser: postgres cannot be started as root"
        try:
            import pwd

            pwd.getpwnam("postgres")
        except KeyError:
            return "running as root and there is no 'postgres' user to run the server"
    return None


class PostgresServer:
    """A throw-away PostgreSQL cluster; :meth:`url` for a database in it."""

    def __init__(self):
        self.bin = _pg_bin()
        self.root = Path(tempfile.mkdtemp(prefix="fixture-pg-"))
        self.data = self.root / "data"
        self.log = self.root / "server.log"
        self.port = 0
        self._as_root = os.geteuid() == 0

    def _run(self, *args: str, check: bool = True) -> subprocess.CompletedProcess:
        cmd = list(args)
        if self._as_root:
            cmd = ["runuser", "-u", "postgres", "--", *cmd]
        return subprocess.run(cmd, check=check, capture_output=True, text=True, timeout=120)

    def start(self) -> PostgresServer:
        os.chmod(self.root, 0o755)
        if self._as_root:
            shutil.chown(self.root, "postgres")
        self._run(str(self.bin / "initdb"), "-D", str(self.data), "-U", "fixture",
                  "-A", "trust", "-E", "UTF8", "--no-sync")
        for _ in range(3):
            self.port = free_port()
            if self._pg_ctl_start():
                return self
        raise RuntimeError(f"postgres did not start:\n{self.log.read_text(errors='replace')}")

    def _pg_ctl_start(self) -> bool:
        # fsync off (a throw-away cluster need not survive the machine crashing), but
        # synchronous_commit stays on: a committed transaction is in the WAL the server wrote,
        # so a crash of the server alone (pause) loses nothing, as in production.
        opts = (f"-p {self.port} -c listen_addresses=127.0.0.1 -k {self.root} "
                f"-c fsync=off -c full_page_writes=off -c max_connections=200")
        done = self._run(str(self.bin / "pg_ctl"), "-D", str(self.data), "-l",
                         str(self.log), "-o", opts, "-w", "-t", "60", "start", check=False)
        return done.returncode == 0

    def pause(self) -> None:
        """Stop the server as a crash would (``-m immediate``), keeping its data and port."""
        self._run(str(self.bin / "pg_ctl"), "-D", str(self.data), "-m", "immediate", "-w",
                  "stop")

    def resume(self) -> None:
        """Start the paused server again on the same port."""
        if not self._pg_ctl_start():
            raise RuntimeError(f"postgres did not restart:\n{self.log.read_text(errors='replace')}")

    def url(self, dbname: str = "postgres") -> str:
        return f"postgresql://fixture@127.0.0.1:{self.port}/{dbname}"

    def create_database(self, name: str) -> str:
        import psycopg

        with psycopg.connect(self.url(), autocommit=True) as conn:
            conn.execute(f'DROP DATABASE IF EXISTS "{name}"')
            conn.execute(f'CREATE DATABASE "{name}"')
        return self.url(name)

    def stop(self) -> None:
        self._run(str(self.bin / "pg_ctl"), "-D", str(self.data), "-m", "immediate", "-w",
                  "stop", check=False)
        shutil.rmtree(self.root, ignore_errors=True)


class DaskCluster:
    """``dask scheduler`` and ``n_workers`` single-threaded ``dask worker`` processes.

    Workers run without a nanny, so ``kill -9`` of a worker's process removes that worker
    for good (a nanny would start a fresh one). The scheduler counts every lost worker
    against a task (``allowed-failures: 0``), so the service sees each loss.
    """

    def __init__(self, log_dir: Path, n_workers: int = 2):
        self.log_dir = Path(log_dir)
        self.log_dir.mkdir(parents=True, exist_ok=True)
        self.n_workers = n_workers
        self.scheduler: subprocess.Popen | None = None
        self.workers: list[subprocess.Popen] = []
        self.address = ""
        self._logs: list = []

    def _env(self) -> dict:
        env = dict(os.environ)
        env["DASK_DISTRIBUTED__SCHEDULER__ALLOWED_FAILURES"] = "0"
        env["DASK_DISTRIBUTED__WORKER__DAEMON"] = "False"
        for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
            env[var] = "1"
        env["PYTHONPATH"] = str(REPO) + os.pathsep + env.get("PYTHONPATH", "")
        return env

    def _popen(self, args: list[str], name: str) -> subprocess.Popen:
        log = open(self.log_dir / f"{name}.log", "ab")
        self._logs.append(log)
        return subprocess.Popen([sys.executable, "-m", *args], cwd=REPO, env=self._env(),
                                stdout=log, stderr=subprocess.STDOUT, start_new_session=True)

    def start(self) -> DaskCluster:
        port = free_port()
        self.address = f"tcp://127.0.0.1:{port}"
        self.scheduler = self._popen(
            ["distributed.cli.dask_scheduler", "--host", "127.0.0.1", "--port", str(port),
             "--no-dashboard"], "scheduler")
        for i in range(self.n_workers):
            self.add_worker(f"worker-{i}")
        self.wait_workers(self.n_workers)
        return self

    def add_worker(self, name: str) -> subprocess.Popen:
        proc = self._popen(
            ["distributed.cli.dask_worker", self.address, "--nthreads", "1", "--no-nanny",
             "--no-dashboard", "--host", "127.0.0.1", "--name", name, "--memory-limit", "0",
             "--death-timeout", "60"], name)
        self.workers.append(proc)
        return proc

    def client(self):
        import distributed

        return distributed.Client(self.address, timeout=30, set_as_default=False)

    def wait_workers(self, n: int, timeout: float = 90.0) -> None:
        deadline = time.monotonic() + scaled(timeout)
        while True:
            try:
                with self.client() as client:
                    client.wait_for_workers(n, timeout=max(1.0, deadline - time.monotonic()))
                    return
            except (OSError, TimeoutError):
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.5)

    def worker_log(self, proc: subprocess.Popen) -> str:
        i = self.workers.index(proc)
        name = f"worker-{i}" if i < self.n_workers else None
        paths = [self.log_dir / f"{name}.log"] if name else sorted(self.log_dir.glob("*.log"))
        return "".join(p.read_text(errors="replace") for p in paths)

    def all_worker_logs(self) -> str:
        return "".join(p.read_text(errors="replace")
                       for p in sorted(self.log_dir.glob("worker-*.log")))

    def stop(self) -> None:
        for proc in [*self.workers, self.scheduler]:
            if proc is not None and proc.poll() is None:
                proc.send_signal(signal.SIGTERM)
        for proc in [*self.workers, self.scheduler]:
            if proc is None:
                continue
            try:
                proc.wait(20)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(10)
            kill_group(proc.pid)  # what it left behind (a forkserver and its children)
        for log in self._logs:
            log.close()
