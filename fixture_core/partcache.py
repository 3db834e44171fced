"""What a solve may reuse from earlier solves of the same part: torque scale and upper limit.

The default torque scale ``L`` and section 2.3's upper limit depend on the part and on the
contact set (the parameters in :data:`CONTACT_SET_PARAMS`), not on the search (seed,
restarts, kicks, alpha, ...). :func:`fixture_core.solve` takes a ``cache``: a plain mutable
mapping that it reads and fills, so that a caller solving one part many times (the service:
one file per mesh and :func:`contact_set_key`) computes them once. The core does no I/O for
it: storing the mapping is the caller's business.

Entries (all JSON-ready):

- ``"torque_scale"``: float, the default ``L``;
- ``"upper_bound"``: ``{"value", "torque_box": {"min", "max"}, "method", "starts",
  "ceiling"}``, the limit found for that torque box;
- ``"signature"``: the candidate count and the reference point of the contact set that
  filled it: a mapping filled on another part or contact set is refused
  (:class:`~fixture_core.errors.InvalidParameterError`) rather than misread.

Why a cached limit stays correct. Section 2.3's problem (1)-(8) bounds the torques by a box,
and every fixture whose torques lie in it is a feasible point, so its maximum is at least
the quality of any such fixture. Without a cache the box is that of the candidates' torques
(the paper's). The candidates' box depends on the search, though: the regions stage refines
the triangles around the chosen contacts, and a sub-triangle's centroid may have a torque
outside the first box. With a cache the box is :func:`surface_torque_box`, the box of the
torques of every point of every allowed triangle (its vertices' torques with the triangle's
normal: the torque is linear in the point). It contains every candidate of any refinement
(the refined triangles lie in the allowed ones, with their normals), so it is the same for
every solve with the same contact-set parameters, and problem (1)-(8) over it is a
relaxation of the candidates' one: its value is a valid limit, at least as large. A cached
value is reused only when this solve's box lies inside the cached one. The reported limit is still ``max(cached value, this fixture's
quality)``, and the result's ``stats.upper_bound.source`` says ``"cache"``. The optimiser
of (1) is a multi-start local one in both cases (:mod:`fixture_core.upper`); a cached value
came from another fixture's start, and a later solve whose quality exceeds it raises the
entry to that quality (a feasible point's value).
"""

from __future__ import annotations

import hashlib
import json

import numpy as np

__all__ = ["CACHE_VERSION", "CONTACT_SET_PARAMS", "cached_upper", "check_signature",
           "contact_set_key", "store_upper", "surface_torque_box"]

#: Bumped whenever what an entry means changes, so that old entries are never read.
CACHE_VERSION = 1

#: ``solve`` parameters that determine the contact set, the allowed candidates and the
#: fixed contacts' wrenches, hence ``L`` and the torque box.
CONTACT_SET_PARAMS = ("target_candidates", "max_edge", "forbidden", "fixed", "body", "bodies",
                      "torque_scale")

_DEFAULTS = {"target_candidates": 20_000, "max_edge": None, "forbidden": None, "fixed": [],
             "body": None, "bodies": "one", "torque_scale": None}


def contact_set_key(params: dict, tolerances=None) -> str:
    """A hex digest of the parameters that determine a cache entry (defaults filled in).

    Parameters
    ----------
    params : dict
        Keyword arguments of :func:`fixture_core.solve` (others are ignored).
    tolerances : Tolerances, optional
        Non-default tolerances change the contact set too.
    """
    chosen = {k: params.get(k, _DEFAULTS[k]) for k in CONTACT_SET_PARAMS}
    if not chosen["forbidden"]:
        chosen["forbidden"] = None
    else:  # empty kinds mean nothing: {"faces": []} is no forbidden region
        chosen["forbidden"] = {k: v for k, v in chosen["forbidden"].items() if v} or None
    chosen["fixed"] = list(chosen["fixed"] or [])
    doc = {"v": CACHE_VERSION, "params": chosen,
           "tolerances": None if tolerances is None else repr(tolerances)}
    text = json.dumps(doc, sort_keys=True, separators=(",", ":"), default=_plain)
    return hashlib.sha256(text.encode()).hexdigest()[:32]


def _plain(value):
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, tuple | set | frozenset):
        return list(value)
    raise TypeError(f"not JSON: {type(value).__name__}")


def surface_torque_box(vertices: np.ndarray, faces: np.ndarray, normals: np.ndarray,
                       rows: np.ndarray, extra: np.ndarray, center: np.ndarray, L: float,
                       chunk: int = 200_000) -> tuple[np.ndarray, np.ndarray]:
    """Box ``(lo, hi)`` ((3,) each) of the torques of every point of triangles ``rows``.

    Parameters
    ----------
    vertices : (V, 3) float64
    faces : (N, 3) int
    normals : (N, 3) float64
        Unit, into the part (as the wrenches take them).
    rows : (m,) int
        The allowed triangles.
    extra : (k, 3) float64
        Torques that must lie in the box too (the fixed contacts').
    center : (3,) float64
    L : float
        Torque scale.
    """
    lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
    if len(extra):
        lo, hi = np.minimum(lo, extra.min(0)), np.maximum(hi, extra.max(0))
    c = np.asarray(center, np.float64)
    for start in range(0, len(rows), chunk):  # bounded temporaries on a million triangles
        r = rows[start:start + chunk]
        n = normals[r]
        for k in range(3):
            tau = np.cross(vertices[faces[r, k]] - c, n) / float(L)
            lo, hi = np.minimum(lo, tau.min(0)), np.maximum(hi, tau.max(0))
    return lo, hi


def check_signature(cache, candidates: int, center) -> None:
    """Refuse a cache filled by another contact set; stamp an empty one with this one's."""
    if cache is None:
        return
    mine = {"v": CACHE_VERSION, "candidates": int(candidates),
            "center": [float(x) for x in center]}
    theirs = cache.get("signature")
    if theirs is None:
        cache["signature"] = mine
    elif theirs != mine:
        from .errors import InvalidParameterError

        raise InvalidParameterError(
            f"the cache was filled by another part or contact set ({theirs}, this one is "
            f"{mine}): use one cache per part and contact_set_key", parameter="cache")


def cached_upper(cache, lo: np.ndarray, hi: np.ndarray, rel_tol: float = 1e-12) -> dict | None:
    """The cached upper-limit entry if this torque box ``[lo, hi]`` ((3,) each) lies in its
    box, else ``None``."""
    if cache is None:
        return None
    entry = cache.get("upper_bound")
    try:
        cmin = np.asarray(entry["torque_box"]["min"], np.float64)
        cmax = np.asarray(entry["torque_box"]["max"], np.float64)
        value = float(entry["value"])
    except (TypeError, KeyError, ValueError):
        return None
    if cmin.shape != (3,) or cmax.shape != (3,) or not np.isfinite(value):
        return None
    slack = rel_tol * max(1.0, float(np.abs(np.r_[cmin, cmax]).max()))
    if np.all(lo >= cmin - slack) and np.all(hi <= cmax + slack):
        return entry
    return None


def store_upper(cache, value: float, lo, hi, method: str, starts: int, ceiling) -> None:
    """Fill ``cache["upper_bound"]`` (no-op without a cache)."""
    if cache is None:
        return
    cache["upper_bound"] = {"value": float(value),
                            "torque_box": {"min": [float(x) for x in lo],
                                           "max": [float(x) for x in hi]},
                            "method": method, "starts": int(starts),
                            "ceiling": None if ceiling is None else float(ceiling)}
