"""The solver's per-part cache (``solve(..., cache=...)``): torque scale and upper limit.

Checked without the library's cache code:

- the second solve of a part with another seed reads the limit from the cache
  (``stats.upper_bound.source``), reports the same value, and that value is still at least
  its own fixture's quality (Qhull on the fixture's wrenches, tests/independent.py);
- the torque box the cached limit was solved over contains the torque of every candidate of
  each solve's own contact mesh (recomputed here from the result's contact set): the cached
  problem is a relaxation of each solve's own, so its value bounds each solve's fixtures;
- the contact-set key ignores the search parameters and changes with every contact-set one.
"""

from __future__ import annotations

import numpy as np
import pytest

import fixture_core as fc
from fixture_core.partcache import contact_set_key
from tests import independent as ind

PART = dict(target_candidates=600, restarts=1, kicks=2)


@pytest.fixture(scope="module")
def part(bracket_mesh):
    return bracket_mesh  # an L-shaped bracket with a hole (tests/conftest.py): no symmetry


def _candidate_torques(result) -> np.ndarray:
    cs = result.contact_set
    frame = result.to_dict()["frame"]
    c = np.asarray(frame["center_of_mass"])
    return np.cross(np.asarray(cs.points) - c, np.asarray(cs.normals)) / frame["torque_scale"]


def test_a_second_solve_reuses_the_limit_and_it_stays_a_limit(part):
    cache: dict = {}
    first = fc.solve(part, seed=0, cache=cache, **PART)
    assert first.to_dict()["stats"]["upper_bound"]["source"] == "computed"
    assert set(cache) == {"torque_scale", "upper_bound", "signature"}
    second = fc.solve(part, seed=3, cache=cache, **PART)
    d1, d2 = first.to_dict(), second.to_dict()
    assert d2["stats"]["upper_bound"]["source"] == "cache"
    assert d2["frame"]["torque_scale"] == d1["frame"]["torque_scale"]
    assert d2["upper_bound"] == pytest.approx(max(d1["upper_bound"], d2["fixture"]["quality"]),
                                              rel=0, abs=0)
    box = cache["upper_bound"]["torque_box"]
    lo, hi = np.asarray(box["min"]), np.asarray(box["max"])
    for result in (first, second):
        tau = _candidate_torques(result)
        assert (tau >= lo - 1e-12).all() and (tau <= hi + 1e-12).all()
        # The limit is at least the fixture's quality, by an independent computation.
        q = ind.hull_quality(ind.fixture_wrenches(result.to_dict()))
        assert result.upper_bound >= q - 1e-9


def test_without_a_cache_nothing_changes(part):
    plain = fc.solve(part, seed=0, **PART).to_dict()
    assert plain["stats"]["upper_bound"]["source"] == "computed"
    assert plain["stats"]["upper_bound"]["torque_box_of"] == "candidates"


def test_other_contact_set_parameters_do_not_share_an_entry():
    base = contact_set_key({"target_candidates": 600})
    assert base == contact_set_key({"target_candidates": 600, "seed": 9, "restarts": 40,
                                    "kicks": 0, "alpha": 0.3, "contacts": 9})
    assert base == contact_set_key({"target_candidates": 600, "forbidden": {"faces": []}})
    others = [{"target_candidates": 601}, {"target_candidates": 600, "max_edge": 0.5},
              {"target_candidates": 600, "forbidden": {"faces": [1]}},
              {"target_candidates": 600, "fixed": [3]}, {"target_candidates": 600, "body": 0},
              {"target_candidates": 600, "bodies": "rigid"},
              {"target_candidates": 600, "torque_scale": 2.0}]
    keys = {contact_set_key(p) for p in others}
    assert base not in keys and len(keys) == len(others)


def test_a_cache_of_another_contact_set_is_refused(part):
    cache: dict = {}
    fc.solve(part, seed=0, cache=cache, **{**PART, "upper_bound": False})
    with pytest.raises(fc.InvalidParameterError, match="another part or contact set"):
        fc.solve(part, seed=0, cache=cache, **{**PART, "target_candidates": 900})
