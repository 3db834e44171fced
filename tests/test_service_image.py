"""The Dockerfile, checked without a Docker engine (there is none on the build machines).

What can go wrong in an image that the rest of the suite would not see: the build context
misses a file the service needs (the web page's static files are package data), the install
differs from the README's, the container's settings (all interfaces) stop it from starting,
or the health check does not work. So this test reads the Dockerfile, copies exactly what its
``COPY`` lines copy into an empty directory, runs its ``pip install .`` there into an empty
target, and starts the installed package with the image's ``ENV`` and ``CMD`` from a
directory outside the repository: the image's install, only without the container.
"""

from __future__ import annotations

import json
import os
import re
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import httpx
import pytest

from .service_support.api import wait_until
from .service_support.server import REPO, free_port

#: It pip-installs the package and starts the installed service: a system test.
pytestmark = pytest.mark.server

DOCKERFILE = REPO / "Dockerfile"


def instructions() -> list[tuple[str, str]]:
    """(INSTRUCTION, arguments) pairs, continuation lines joined, comments dropped."""
    text = re.sub(r"\\\n", " ", DOCKERFILE.read_text())
    out = []
    for line in text.splitlines():
        line = line.strip()
        if line and not line.startswith("#"):
            word, _, rest = line.partition(" ")
            out.append((word.upper(), rest.strip()))
    return out


def of(kind: str) -> list[str]:
    return [rest for word, rest in instructions() if word == kind]


def image_env() -> dict[str, str]:
    env = {}
    for rest in of("ENV"):
        for item in shlex.split(rest):
            key, _, value = item.partition("=")
            env[key] = value
    return env


def test_dockerfile_has_what_the_issue_asks():
    assert re.fullmatch(r"python:3\.11-slim", of("FROM")[0]), of("FROM")
    users = of("USER")
    assert users and users[-1] not in ("root", "0"), "the service must not run as root"
    assert any("pip install ." in run for run in of("RUN")), "the README's install: pip install ."
    assert of("VOLUME") == ['["/data"]'] and image_env()["FIXTURE_DATA_DIR"] == "/data"
    assert "/healthz" in of("HEALTHCHECK")[0]
    assert json.loads(of("CMD")[-1]) == ["python", "-m", "service"]
    assert of("EXPOSE") == [image_env()["FIXTURE_PORT"]]


@pytest.fixture(scope="module")
def installed(tmp_path_factory) -> Path:
    """The Dockerfile's build context copied and installed with its own pip command."""
    root = tmp_path_factory.mktemp("image")
    src, site = root / "src", root / "site"
    src.mkdir()
    for rest in of("COPY"):
        *sources, _dest = shlex.split(rest)
        for name in sources:
            path = REPO / name
            target = src / name
            if path.is_dir():
                shutil.copytree(path, target, ignore=shutil.ignore_patterns("__pycache__"))
            else:
                shutil.copy2(path, target)
    # The image installs the dependencies too; here they come from the test environment, so
    # only the project itself goes into the empty target (what the context must provide).
    done = subprocess.run(
        [sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--target", str(site),
         str(src)], capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    return site


def start(site: Path, workdir: Path, **extra) -> tuple[subprocess.Popen, int]:
    port = free_port()
    env = {k: v for k, v in os.environ.items() if not k.startswith("FIXTURE_")}
    env.update(image_env())
    env.update({"FIXTURE_PORT": str(port), "FIXTURE_DATA_DIR": str(workdir / "data"),
                "FIXTURE_WORKERS": "1", "PYTHONPATH": str(site), **extra})
    cmd = json.loads(of("CMD")[-1])
    assert cmd[0] == "python"
    proc = subprocess.Popen([sys.executable, *cmd[1:]], cwd=workdir, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    return proc, port


def test_installed_package_comes_from_the_context(installed, tmp_path):
    done = subprocess.run(
        [sys.executable, "-c", "import service, fixture_core; print(service.__file__); "
         "print(fixture_core.__file__)"],
        cwd=tmp_path, env={**os.environ, "PYTHONPATH": str(installed)},
        capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert all(line.startswith(str(installed)) for line in done.stdout.split()), done.stdout
    static = installed / "service" / "static"
    repo_static = sorted(p.relative_to(REPO / "service" / "static")
                         for p in (REPO / "service" / "static").rglob("*") if p.is_file())
    assert sorted(p.relative_to(static) for p in static.rglob("*") if p.is_file()) == repo_static


def test_image_refuses_to_serve_all_interfaces_without_keys(installed, tmp_path):
    proc, _ = start(installed, tmp_path)
    out, _ = proc.communicate(timeout=120)
    assert proc.returncode != 0
    assert "refusing to listen on 0.0.0.0 without API keys" in out


def test_image_serves_with_keys_and_its_healthcheck_passes(installed, tmp_path):
    proc, port = start(installed, tmp_path, FIXTURE_API_KEYS="change-me")
    try:
        base = f"http://127.0.0.1:{port}"

        def healthy() -> bool:
            assert proc.poll() is None, proc.stdout.read()
            try:
                return httpx.get(base + "/healthz", timeout=2).status_code == 200
            except httpx.TransportError:
                return False

        wait_until(healthy, bool, timeout=90, interval=0.2)  # the installed service came up
        # The HEALTHCHECK command exactly as the image runs it (exec form).
        check = json.loads(re.sub(r"^.*?CMD\s+", "", of("HEALTHCHECK")[0]))
        assert check[0] == "python"
        done = subprocess.run([sys.executable, *check[1:]], env={**os.environ,
                              "FIXTURE_PORT": str(port)}, capture_output=True, timeout=30)
        assert done.returncode == 0, done.stderr
        # The web page and the vendored three.js come from the installed package data.
        page = httpx.get(base + "/", timeout=10)
        assert page.status_code == 200
        assert page.text == (REPO / "service" / "static" / "index.html").read_text()
        three = httpx.get(base + "/static/vendor/three.module.min.js", timeout=10)
        assert three.status_code == 200
        assert three.content == (REPO / "service/static/vendor/three.module.min.js").read_bytes()
        assert httpx.get(base + "/v1/meshes", timeout=10).status_code == 401
        listed = httpx.get(base + "/v1/jobs", headers={"X-API-Key": "change-me"}, timeout=10)
        assert listed.status_code == 200 and listed.json()["items"] == []
    finally:
        proc.terminate()
        proc.wait(timeout=30)


def test_make_installs_from_the_lock_file():
    """`make serve` / `make test` install the runtime dependencies at the image's pins."""
    make = (REPO / "Makefile").read_text()
    install = [line for line in make.splitlines() if "pip install" in line and ".[test]" in line]
    assert install and all(re.search(r"(--constraint|-c)\s+constraints\.txt", line)
                           for line in install), install
    assert re.search(r"^\$\(STAMP\):.*constraints\.txt", make, re.M)


def test_image_installs_from_the_lock_file():
    """constraints.txt pins every runtime dependency, within pyproject's ranges."""
    from packaging.requirements import Requirement
    from packaging.utils import canonicalize_name

    install = next(run for run in of("RUN") if "pip install ." in run)
    assert re.search(r"(--constraint|-c)\s+constraints\.txt", install), install
    assert any("constraints.txt" in shlex.split(rest)[:-1] for rest in of("COPY"))
    pins = {}
    for line in (REPO / "constraints.txt").read_text().splitlines():
        line = line.split("#", 1)[0].strip()
        if line:
            req = Requirement(line)
            (spec,) = req.specifier
            assert spec.operator == "==", line
            pins[canonicalize_name(req.name)] = spec.version
    import tomllib

    project = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]
    assert project["license"] == "MIT"  # an SPDX expression, not the deprecated table
    for dep in project["dependencies"]:
        req = Requirement(dep)
        name = canonicalize_name(req.name)
        assert name in pins, f"{name} is not pinned in constraints.txt"
        assert req.specifier.contains(pins[name]), (name, pins[name], str(req.specifier))
