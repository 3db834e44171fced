"""Whether a pass may use its compiled kernels: large inputs, numba already loaded.

Importing numba and its LLVM library costs about 0.3 s and 190 MB of address space, more
than a compiled pass saves below about a million rows. So the compiled forms
(:mod:`fixture_core.loadkernel`, :mod:`fixture_core.passkernel`) are taken only for large
inputs in a process that has loaded numba already: a job's worker (its forkserver preloads
the kernels, and so does an inspection started from that forkserver) or a process that ran
a search. The service's API process (which computes regions for a new alpha), a process
that would have to import numba for it (an inspection under its address-space limit
without the preload) and a library user who never solved keep the numpy forms. Both forms
give the same bits.
"""

from __future__ import annotations

import importlib
import sys

__all__ = ["COMPILED_MIN_ROWS", "compiled", "writeable"]

#: Candidates from which the solve's compiled passes (:mod:`fixture_core.passkernel`) are
#: used where numba is loaded.
COMPILED_MIN_ROWS = 50_000


def compiled(module: str, n_rows: int, min_rows: int | None = None):
    """The kernel module ``fixture_core.<module>``, or None (use the numpy form).

    Parameters
    ----------
    module : str
        ``"loadkernel"`` or ``"passkernel"``.
    n_rows : int
        The input's size (triangles, candidates).
    min_rows : int, optional
        The smallest size for the compiled form (default :data:`COMPILED_MIN_ROWS`).
    """
    if n_rows < (COMPILED_MIN_ROWS if min_rows is None else min_rows):
        return None
    if "numba" not in sys.modules:
        return None
    return importlib.import_module(f"{__package__}.{module}")


def writeable(*arrays) -> bool:
    """Whether every array is writeable: the kernels' signatures take writeable arrays
    (a read-only one, such as trimesh's cached properties, goes the numpy way)."""
    return all(a.flags.writeable for a in arrays)
