import numpy as np
import pytest
from partitiontools import tube_partition
from synthetic import face_like

from animsynth.nodes.kernels.errors import InvalidInput
from animsynth.nodes.kernels.linalg import SPDSolver
from animsynth.nodes.kernels.mesh import bounding_box_diagonal, face_centroids
from animsynth.nodes.kernels.scribble import scribble_mask, selected_faces
from animsynth.nodes.kernels.weights import PartitionBlend, geodesic_weights, scribble_distance


def _left_selected():
    tube, parts = tube_partition()
    mesh = tube.animation.reference
    blend = PartitionBlend(mesh.faces, parts)
    left = parts == parts[tube.left][0]
    return tube, parts, blend, blend.weights(selected_faces(parts, left))


def test_weights_hold_stiff_parts_and_blend_across_band():
    tube, parts, _, weights = _left_selected()
    left = parts == parts[tube.left][0]
    other_stiff = (parts >= 0) & ~left
    np.testing.assert_allclose(weights[left], 1.0, atol=1e-3)
    np.testing.assert_allclose(weights[other_stiff], 0.0, atol=1e-3)
    assert weights.min() >= 0 and weights.max() <= 1
    # Across the joint the weight falls from the selected left to the right half:
    # ring averages must decrease along x and take intermediate values.
    mesh = tube.animation.reference
    x = face_centroids(mesh.vertices, mesh.faces)[:, 0]
    flexible = parts < 0
    rings = np.unique(np.round(x[flexible], 6))
    means = np.array([weights[flexible & (np.round(x, 6) == r)].mean() for r in rings])
    assert (np.diff(means) < 1e-6).all()
    assert ((means > 0.05) & (means < 0.95)).sum() >= 2


def test_factorization_reused_across_selection_changes():
    tube, parts, blend, first = _left_selected()
    factored = SPDSolver.factored
    right = selected_faces(parts, parts == parts[np.flatnonzero(tube.right)[-1]])
    second = blend.weights(right)
    blend.weights(np.zeros(len(parts), dtype=bool))
    assert SPDSolver.factored == factored  # new selections, no new factorization
    # Symmetric selections give complementary weights on the stiff faces.
    np.testing.assert_allclose((first + second)[parts >= 0], 1.0, atol=1e-3)


def test_piece_without_stiff_faces_keeps_zero_weight():
    faces = np.array([[0, 1, 2], [1, 3, 2], [4, 5, 6]])
    blend = PartitionBlend(faces, np.array([0, 0, -1]))
    np.testing.assert_allclose(blend.weights(np.array([True, True, False])), [1, 1, 0], atol=1e-3)


def test_selection_of_wrong_length_is_rejected():
    _, parts, blend, _ = _left_selected()
    with pytest.raises(InvalidInput, match="selection has shape"):
        blend.weights(np.zeros(len(parts) + 1, dtype=bool))


def test_geodesic_weights_fall_from_one_to_zero_over_the_distance():
    face = face_like()
    mesh = face.mesh
    scribbled = scribble_mask(mesh.vertices, mesh.faces, spheres=[(face.mouth_center, 0.25)])
    distance = 0.15
    weights = geodesic_weights(mesh.vertices, mesh.faces, scribbled, distance)
    reach = scribble_distance(mesh.vertices, mesh.faces, scribbled) / bounding_box_diagonal(mesh.vertices)
    np.testing.assert_allclose(weights[scribbled], 1.0, atol=1e-3)
    np.testing.assert_allclose(weights[reach > distance], 0.0, atol=1e-3)
    band = ~scribbled & (reach <= distance)
    bins = np.digitize(reach[band], np.linspace(0, distance, 6))
    means = np.array([weights[band][bins == b].mean() for b in np.unique(bins)])
    assert (np.diff(means) < 0).all()
    assert means[0] > 0.6 and means[-1] < 0.3


def test_geodesic_weights_scale_invariant():
    face = face_like(subdivisions=3)
    mesh = face.mesh
    scribbled = scribble_mask(mesh.vertices, mesh.faces, spheres=[(face.brow_center, 0.3)])
    plain = geodesic_weights(mesh.vertices, mesh.faces, scribbled, 0.2)
    scaled = geodesic_weights(1000 * mesh.vertices, mesh.faces, scribbled, 0.2)
    np.testing.assert_allclose(plain, scaled, atol=1e-9)


def test_geodesic_weights_need_a_scribble():
    mesh = face_like(subdivisions=2).mesh
    with pytest.raises(InvalidInput, match="at least one face"):
        geodesic_weights(mesh.vertices, mesh.faces, np.zeros(mesh.n_faces, dtype=bool), 0.1)
