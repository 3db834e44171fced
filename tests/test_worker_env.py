"""What a worker or inspection process sets before numpy loads (service/worker.py)."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

PROBE = ("import service.worker, os; from numpy._core import multiarray as m; "
         "print(m._get_madvise_hugepage(), os.environ['OPENBLAS_NUM_THREADS'])")


def _probe(**env) -> str:
    base = {k: v for k, v in os.environ.items() if k != "NUMPY_MADVISE_HUGEPAGE"}
    done = subprocess.run([sys.executable, "-c", PROBE], env={**base, **env},
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    return done.stdout.split()


@pytest.mark.parametrize("env, advice", [({}, "False"), ({"NUMPY_MADVISE_HUGEPAGE": "1"}, "True")])
def test_worker_processes_drop_huge_page_advice_unless_the_operator_sets_it(env, advice):
    assert _probe(**env) == [advice, "1"]
