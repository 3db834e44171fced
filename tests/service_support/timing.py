"""How slow this machine is right now, and waits whose bounds scale with it.

CI runs on a shared 2-core machine that may be busy: a bound that is generous on a quiet
machine can be short under load. At session start ``tests/conftest.py`` times a fixed
pure-Python loop (:func:`measure_speed_factor`) against :data:`REFERENCE_S`, its time on the
quiet 2-core development machine, and puts the ratio in the ``FIXTURE_TEST_SPEED_FACTOR``
environment variable (so pytest-xdist workers and subprocesses see the same value). Wait
bounds are multiplied by it (:func:`scaled`): they stop a hung test, they measure nothing.
"""

from __future__ import annotations

import os
import statistics
import time

__all__ = ["ENV", "REFERENCE_S", "measure_speed_factor", "scaled", "speed_factor"]

ENV = "FIXTURE_TEST_SPEED_FACTOR"

#: Seconds :func:`_spin` takes on the quiet 2-core development machine (the fastest of 40
#: runs, 0.035 s; rounded down so that a quiet machine measures a factor of about 1).
REFERENCE_S = 0.035
#: Bounds on the factor: never shorten a bound, never stretch it past reason.
MIN_FACTOR, MAX_FACTOR = 1.0, 8.0


def _spin() -> float:
    """Wall-clock seconds of a fixed CPU-bound loop (300,000 multiply-modulo steps)."""
    start = time.perf_counter()
    x = 0
    for i in range(300_000):
        x += i * i % 7
    return time.perf_counter() - start


def measure_speed_factor(runs: int = 7) -> float:
    """Median wall time of :func:`_spin` over ``runs`` runs, over :data:`REFERENCE_S`.

    Wall time, not CPU time: on a machine whose cores are taken by other work the loop gets
    a share of a core, and its wall time grows as every other wait of the tests does. The
    median keeps one lucky or unlucky time slice from deciding it. About 0.3-1 s in all.
    """
    median = statistics.median(_spin() for _ in range(runs))
    return round(min(MAX_FACTOR, max(MIN_FACTOR, median / REFERENCE_S)), 2)


def speed_factor() -> float:
    """The factor measured at session start (``1.0`` outside pytest, or if unset)."""
    try:
        return min(MAX_FACTOR, max(MIN_FACTOR, float(os.environ.get(ENV, "1"))))
    except ValueError:
        return 1.0


def scaled(seconds: float) -> float:
    """A wait bound of ``seconds`` on the quiet machine, stretched by the speed factor."""
    return seconds * speed_factor()
