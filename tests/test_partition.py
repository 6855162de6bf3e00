import numpy as np
import scipy.sparse as sp
from partitiontools import tube_partition

from animsynth.nodes.kernels.partition import stiff_parts, target_flexibility


def test_tube_splits_into_two_stiff_halves_and_a_flexible_band():
    tube, parts = tube_partition()
    mesh = tube.animation.reference
    away = np.abs(mesh.vertices[mesh.faces].mean(axis=1)[:, 0]) > 0.5
    flexible = parts < 0
    # Faces of the halves away from the joint are stiff, one part per half; only the
    # band and the halves' faces touching it can be flexible.
    left, right = np.unique(parts[tube.left & ~flexible]), np.unique(parts[tube.right & ~flexible])
    assert len(left) == 1 and len(right) == 1 and left[0] != right[0]
    assert not flexible[away].any()
    assert flexible[tube.band].mean() > 0.5 and not flexible[away].any()
    # Parts other than the two halves can only be small stiff islands inside the band.
    others = ~np.isin(parts, [left[0], right[0]]) & ~flexible
    assert tube.band[others].all()


def test_stiff_parts_are_numbered_by_first_face():
    faces = np.array([[0, 1, 2], [1, 3, 2], [3, 4, 2], [4, 5, 2], [5, 6, 2]])
    parts = stiff_parts(faces, np.array([0.5, 0.0, 0.0, 0.9, 0.0]))
    # Faces 1-2 are stiff neighbours; face 4 is stiff but alone; 0 and 3 flexible.
    np.testing.assert_array_equal(parts, [-1, 0, 0, -1, -1])


def test_target_flexibility_averages_source_faces():
    correspondence = sp.csr_matrix(np.array([[0.5, 0.5, 0.0], [0.0, 0.0, 1.0]]))
    np.testing.assert_allclose(target_flexibility(correspondence, np.array([0.2, 0.4, 1.0])), [0.3, 1.0])
