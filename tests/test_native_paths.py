"""Fast paths for large native meshes (issue 13) against the computations they replace."""

import numpy as np
import trimesh

import fixture_core as fc
from fixture_core.wrench import default_torque_scale, face_torque_scale


def test_face_torque_scale_is_the_corner_maximum_to_the_bit():
    rng = np.random.default_rng(3)
    part = fc.load_part(trimesh.creation.icosphere(3))
    cs = fc.build_contact_set(part, target_candidates=5000)
    center = part.center_of_mass + rng.normal(size=3) * 0.1
    for faces in (cs.faces, cs.faces[rng.random(len(cs.faces)) < 0.3], cs.faces[:1]):
        # The old gather: every corner of every face, shared vertices many times over.
        assert face_torque_scale(cs.vertices, faces, center) == \
            default_torque_scale(cs.vertices[faces.ravel()], center)
