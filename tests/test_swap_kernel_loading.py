"""numba stays out of the API process, and its compiled kernels are cached once per install."""

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]

API = r"""
import sys, tempfile
from service.core.config import Settings
from service.main import create_app
import service.executors.local, service.executors.inspect, service.worker  # the dispatcher's imports
with tempfile.TemporaryDirectory() as tmp:
    app = create_app(Settings(data_dir=tmp, _env_file=None))
loaded = sorted(m for m in sys.modules if m.split(".")[0] in ("numba", "llvmlite")
                or m in ("fixture_core.swapkernel", "fixture_core.searchkernel",
                         "fixture_core.loadkernel", "fixture_core.passkernel",
                         "fixture_core.chainkernel"))
print(loaded)
"""


def test_the_api_process_never_imports_numba():
    done = subprocess.run([sys.executable, "-c", API], cwd=REPO, capture_output=True, text=True,
                          timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    assert done.stdout.strip().splitlines()[-1] == "[]", done.stdout


def test_only_the_search_imports_the_kernel_module():
    kernels = ("swapkernel.py", "searchkernel.py", "loadkernel.py", "passkernel.py",
               "chainkernel.py")
    users = sorted(p.name for p in (REPO / "fixture_core").glob("*.py")
                   if any(k[:-3] in p.read_text(encoding="utf-8") for k in kernels)
                   and p.name not in kernels)
    # climb.py is the Python side of searchkernel, optimize.py of swapkernel, merge.py and
    # corners.py of loadkernel, wrench.py, extent.py and edges.py of passkernel; compiled.py
    # imports loadkernel and passkernel when asked (both take swapkernel's compile options).
    assert users == ["climb.py", "compiled.py", "corners.py", "edges.py", "extent.py",
                     "merge.py", "optimize.py", "wrench.py"]
    for name in users:
        src = (REPO / "fixture_core" / name).read_text(encoding="utf-8")
        # Imported inside a function only (no module-level import of it or of numba).
        top = [line for line in src.splitlines() if line.startswith(("import ", "from "))]
        assert not [line for line in top if "kernel" in line or "numba" in line], top


STATS = r"""
import numpy as np
from fixture_core import optimize, swapkernel
rng = np.random.default_rng(0)
W = rng.normal(size=(300, 6))
optimize.optimize_exact(W, np.arange(7), np.ones(7, bool), np.arange(300), rng.normal(size=(300, 3)), 0.1)
hits = sum(swapkernel.best_swap.stats.cache_hits.values())
misses = sum(swapkernel.best_swap.stats.cache_misses.values())
print(hits, misses)
"""


@pytest.mark.slow
def test_a_fresh_copy_compiles_once_and_later_processes_load_the_cache(tmp_path):
    """As in a fresh clone: no __pycache__, so the first process compiles (into the
    package's own __pycache__) and the next one loads the compiled code."""
    shutil.copytree(REPO / "fixture_core", tmp_path / "fixture_core",
                    ignore=shutil.ignore_patterns("__pycache__"))
    env = {"PATH": "/usr/bin:/bin", "PYTHONPATH": str(tmp_path), "OPENBLAS_NUM_THREADS": "1"}
    runs = []
    for _ in range(2):
        done = subprocess.run([sys.executable, "-c", STATS], cwd=tmp_path, env=env,
                              capture_output=True, text=True, timeout=600)
        assert done.returncode == 0, done.stderr[-3000:]
        runs.append(tuple(int(x) for x in done.stdout.split()[-2:]))
    assert runs[0] == (0, 1), runs  # compiled
    assert runs[1] == (1, 0), runs  # loaded from the cache
    assert list((tmp_path / "fixture_core" / "__pycache__").glob("swapkernel.best_swap*.nbi"))


NO_CACHE = r"""
import numpy as np
import numba.core.caching as caching
caching.CacheImpl._locator_classes = []  # as where no folder for a cache is writable
from fixture_core import optimize
rng = np.random.default_rng(0)
W = rng.normal(size=(300, 6))
o = optimize.optimize_exact(W, np.arange(7), np.ones(7, bool), np.arange(300), rng.normal(size=(300, 3)))
print(o.iterations >= 1, optimize._kernels().best_swap._cache.__class__.__name__)
"""


@pytest.mark.slow
def test_without_a_writable_cache_the_kernels_still_compile(tmp_path):
    done = subprocess.run([sys.executable, "-c", NO_CACHE], cwd=tmp_path, capture_output=True,
                          text=True, timeout=600,
                          env={"PATH": "/usr/bin:/bin", "PYTHONPATH": str(REPO)})
    assert done.returncode == 0, done.stderr[-3000:]
    assert done.stdout.split() == ["True", "NullCache"], done.stdout
