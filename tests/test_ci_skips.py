"""The CI skip rule (tests/ci_skips.py), run on a tiny suite in a real pytest subprocess."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import pytest

from tests.ci_skips import load_allowlist
from tests.service_support.server import REPO

SUITE = {
    "test_mixed.py": """
        import pytest

        @pytest.fixture
        def needs_tool():
            pytest.skip("the tool is not installed")

        def test_passes():
            assert True

        def test_skips_in_the_test():
            pytest.skip("chromium is missing")

        @pytest.mark.skip(reason="marked to skip")
        def test_marked():
            pass

        def test_skips_in_a_fixture(needs_tool):
            pass

        @pytest.mark.xfail(reason="a known bug", strict=True)
        def test_expected_failure():
            assert False
        """,
    "test_module_skip.py": """
        import pytest

        pytest.skip("this module needs PostgreSQL", allow_module_level=True)

        def test_never_collected():
            pass
        """,
}
SKIPS = ["test_mixed.py::test_skips_in_the_test", "test_mixed.py::test_marked",
         "test_mixed.py::test_skips_in_a_fixture", "test_module_skip.py"]


@pytest.fixture(scope="module")
def suite(tmp_path_factory):
    root = tmp_path_factory.mktemp("ci-skips")
    (root / "pytest.ini").write_text("[pytest]\naddopts = -rA\n")
    for name, text in SUITE.items():
        (root / name).write_text(textwrap.dedent(text))
    return root


def run(suite, ci: str | None, allowlist: str = "") -> subprocess.CompletedProcess:
    (suite / "allow.txt").write_text(allowlist)
    env = {k: v for k, v in os.environ.items() if k not in ("CI", "PYTEST_ADDOPTS")}
    env["FIXTURE_SKIP_ALLOWLIST"] = str(suite / "allow.txt")
    env["PYTEST_DISABLE_PLUGIN_AUTOLOAD"] = "1"  # only the plugin under test: a quick start
    if ci is not None:
        env["CI"] = ci
    return subprocess.run(
        [sys.executable, "-m", "pytest", "-p", "tests.ci_skips", "-p", "no:cacheprovider",
         "-c", str(suite / "pytest.ini"), "--rootdir", str(suite), str(suite)],
        cwd=REPO, env=env, capture_output=True, text=True, timeout=120)


def test_outside_ci_skips_are_skips(suite):
    done = run(suite, ci=None)
    assert done.returncode == 0, done.stdout + done.stderr
    assert "1 passed, 4 skipped, 1 xfailed" in done.stdout, done.stdout


def test_under_ci_every_skip_fails_and_names_its_test_and_reason(suite):
    done = run(suite, ci="true")
    assert done.returncode == 1, done.stdout + done.stderr
    summary = done.stdout.split("skips that fail the run under CI=true", 1)[1]
    for nodeid in SKIPS:
        assert nodeid in summary, (nodeid, done.stdout)
    for reason in ("chromium is missing", "marked to skip", "the tool is not installed",
                   "this module needs PostgreSQL"):
        assert reason in summary, (reason, done.stdout)
    # The skip in a test fails it; the marker's and the fixture's act at set-up: errors.
    # The module skipped whole still counts as a skip but fails the run; the expected
    # failure stays one.
    assert "1 failed, 1 passed, 1 skipped, 1 xfailed, 2 errors" in done.stdout, done.stdout


def test_under_ci_skips_on_the_allow_list_stay_skips(suite):
    allow = ("# a comment, then patterns with reasons\n"
             "test_mixed.py::test_skips_* | the tool is optional on CI machines\n"
             "test_mixed.py::test_marked | a skip marker kept on purpose\n"
             "test_module_skip.py | PostgreSQL is not on CI machines\n")
    done = run(suite, ci="true", allowlist=allow)
    assert done.returncode == 0, done.stdout + done.stderr
    assert "1 passed, 4 skipped, 1 xfailed" in done.stdout, done.stdout


def test_under_ci_one_missing_entry_is_enough_to_fail(suite):
    allow = ("test_mixed.py::test_skips_* | optional\n"
             "test_module_skip.py | optional\n")
    done = run(suite, ci="1", allowlist=allow)
    assert done.returncode == 1, done.stdout + done.stderr
    assert "1 passed, 3 skipped, 1 xfailed, 1 error" in done.stdout, done.stdout
    assert "test_mixed.py::test_marked" in done.stdout.split("under CI=true", 1)[1]


def test_an_entry_without_a_reason_is_refused(tmp_path):
    path = tmp_path / "allow.txt"
    path.write_text("# fine\n\ntests/test_a.py::test_b | why\ntests/test_c.py::test_d\n")
    with pytest.raises(pytest.UsageError, match="allow.txt:4"):
        load_allowlist(path)
    path.write_text("tests/test_a.py::* | the reason\n")
    assert load_allowlist(path) == [("tests/test_a.py::*", "the reason")]


def test_the_projects_allow_list_is_short_and_every_entry_has_a_reason():
    entries = load_allowlist(REPO / "tests" / "skip_allowlist.txt")
    assert len(entries) <= 10, entries
    assert all(len(reason) >= 10 for _, reason in entries), entries
