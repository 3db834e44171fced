"""Under ``CI=true`` a skipped test fails the run, unless the allow-list says why it may skip.

A skip on a developer's machine says what is missing there (chromium, PostgreSQL, the shared
meshes). In CI the same skip would hide a missing install step behind a green run, so when
the ``CI`` environment variable is ``true`` (or ``1``/``yes``) every skip, whether at
collection, in a fixture or in the test, is turned into a failure that names the test and
the skip's reason, unless the test's node id matches an entry of the allow-list. A module
skipped whole at collection is listed and fails the run at its end (exit status 1) without
stopping the other tests.

The allow-list is ``tests/skip_allowlist.txt`` (or the file named by ``FIXTURE_SKIP_ALLOWLIST``):
one entry a line, ``<node-id pattern> | <why it may skip in CI>``, where the pattern is an
``fnmatch`` pattern matched against the whole node id (``tests/test_x.py::test_y[*]``).
Blank lines and ``#`` comments are ignored; an entry without a reason is a usage error.
Expected failures (``xfail``) are not skips and are left alone.

``tests/conftest.py`` imports the hooks below; ``tests/test_ci_skips.py`` runs them on a
tiny suite in a subprocess (``-p tests.ci_skips``).
"""

from __future__ import annotations

import fnmatch
import os
from pathlib import Path

import pytest

__all__ = ["ci_enabled", "load_allowlist", "pytest_collectreport", "pytest_runtest_makereport",
           "pytest_sessionfinish", "pytest_terminal_summary"]

ALLOWLIST = Path(__file__).with_name("skip_allowlist.txt")
PREFIX = "skipped under CI=true and not on the skip allow-list"

_state: dict = {}


def ci_enabled() -> bool:
    """Whether this run is CI's: ``CI`` is ``true``, ``1`` or ``yes`` (any case)."""
    return os.environ.get("CI", "").strip().lower() in ("true", "1", "yes")


def load_allowlist(path: Path) -> list[tuple[str, str]]:
    """``(pattern, reason)`` entries of an allow-list file (none if it does not exist)."""
    if not path.is_file():
        return []
    entries = []
    for number, raw in enumerate(path.read_text().splitlines(), 1):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        pattern, sep, reason = (part.strip() for part in line.partition("|"))
        if not sep or not pattern or not reason:
            raise pytest.UsageError(f"{path}:{number}: expected '<node-id pattern> | <reason>'"
                                    f", got {raw!r}")
        entries.append((pattern, reason))
    return entries


def _allowlist() -> tuple[Path, list[tuple[str, str]]]:
    if "allowlist" not in _state:
        path = Path(os.environ.get("FIXTURE_SKIP_ALLOWLIST", ALLOWLIST))
        _state["allowlist"] = (path, load_allowlist(path))
    return _state["allowlist"]


def _allowed(nodeid: str) -> bool:
    return any(fnmatch.fnmatchcase(nodeid, pattern) for pattern, _ in _allowlist()[1])


def _skip_reason(report) -> str:
    longrepr = report.longrepr
    if isinstance(longrepr, tuple) and len(longrepr) == 3:
        return str(longrepr[2]).removeprefix("Skipped: ")
    return str(longrepr)


def _fail_if_forbidden(report) -> None:
    """Turn ``report``, if a skip not on the allow-list, into a failure (under CI only)."""
    if not report.skipped or hasattr(report, "wasxfail") or not ci_enabled():
        return
    if _allowed(report.nodeid):
        return
    report.outcome = "failed"
    report.longrepr = (f"{PREFIX} ({_allowlist()[0]}): {report.nodeid}\n  the skip's reason: "
                       f"{_skip_reason(report)}")


@pytest.hookimpl(wrapper=True)
def pytest_runtest_makereport(item, call):
    report = yield
    _fail_if_forbidden(report)
    return report


def pytest_collectreport(report):
    """A module (or class) skipped whole: recorded, and the run fails at its end.

    Not turned into a collection error: that would stop the run before any test and hide
    every other result. With pytest-xdist the controller receives the workers' skipped
    collection reports, so this runs where the exit status is decided.
    """
    if report.skipped and ci_enabled() and not _allowed(report.nodeid):
        _state.setdefault("collection", {})[report.nodeid] = _skip_reason(report)


def pytest_sessionfinish(session, exitstatus):
    if _state.get("collection") and not hasattr(session.config, "workerinput") \
            and session.exitstatus == pytest.ExitCode.OK:
        session.exitstatus = pytest.ExitCode.TESTS_FAILED


def pytest_terminal_summary(terminalreporter, exitstatus, config):
    """List the forbidden skips together (with pytest-xdist, from the workers' reports)."""
    if not ci_enabled():
        return
    failed = [(r.nodeid, str(r.longrepr).split("the skip's reason: ", 1)[-1])
              for kind in ("failed", "error") for r in terminalreporter.stats.get(kind, [])
              if PREFIX in str(getattr(r, "longrepr", ""))]
    failed += sorted(_state.get("collection", {}).items())
    if failed:
        terminalreporter.section("skips that fail the run under CI=true", sep="=", red=True)
        for nodeid, reason in failed:
            terminalreporter.line(f"{nodeid}: {reason}")
        terminalreporter.line(f"Install what they need, or add '<pattern> | <reason>' to "
                              f"{_allowlist()[0]}.")
