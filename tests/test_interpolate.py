"""Blending and compounding gradients through their polar factors (section 3.2.2)."""

import numpy as np
import pytest

from animsynth.nodes.kernels.errors import InvalidInput
from animsynth.nodes.kernels.gradients import PolarGradients
from animsynth.nodes.kernels.layering import apply_layer, blend_gradients, compound_gradients
from animsynth.nodes.kernels.rotations import axis_angle_quaternions, matrices_from_quaternions

Z = np.array([0.0, 0.0, 1.0])


def rotations_about_z(angles) -> np.ndarray:
    """(k, m, 3, 3) rotations about z by angles of shape (k, m)."""
    return matrices_from_quaternions(axis_angle_quaternions(Z, np.asarray(angles, dtype=float)))


def angle_about_z(matrices: np.ndarray) -> np.ndarray:
    return np.arctan2(matrices[..., 1, 0], matrices[..., 0, 0])


def random_polar(k: int, m: int, seed: int) -> PolarGradients:
    rng = np.random.default_rng(seed)
    return PolarGradients.from_matrices(np.eye(3) + 0.4 * rng.normal(size=(k, m, 3, 3)))


def test_weights_zero_and_one_return_the_inputs_bitwise():
    base, layer = random_polar(3, 6, seed=0), random_polar(3, 6, seed=1)
    weights = np.array([0.0, 1.0, 0.5, 0.0, 1.0, 0.25])
    blended = blend_gradients(base, layer, weights)
    assert np.array_equal(blended.matrices[:, [0, 3]], base.matrices[:, [0, 3]])
    assert np.array_equal(blended.matrices[:, [1, 4]], layer.matrices[:, [1, 4]])
    assert not np.allclose(blended.matrices[:, 2], base.matrices[:, 2])


def test_blending_rotations_interpolates_the_angle_without_shrinking():
    base = PolarGradients.from_matrices(rotations_about_z(np.zeros((2, 3))))
    layer = PolarGradients.from_matrices(rotations_about_z(np.full((2, 3), np.pi / 2)))
    blended = blend_gradients(base, layer, np.array([0.25, 0.5, 0.75]))
    assert np.allclose(angle_about_z(blended.matrices), [np.pi / 8, np.pi / 4, 3 * np.pi / 8])
    assert np.allclose(np.linalg.det(blended.matrices), 1.0)
    # the linear blend a naive implementation would give shrinks the face
    assert np.linalg.det(0.5 * (base.matrices + layer.matrices))[0, 1] < 0.99


def test_blending_stretches_is_linear():
    base = PolarGradients.from_matrices(np.broadcast_to(np.diag([1.0, 2, 3]), (1, 1, 3, 3)))
    layer = PolarGradients.from_matrices(np.broadcast_to(np.diag([3.0, 2, 1]), (1, 1, 3, 3)))
    blended = blend_gradients(base, layer, np.array([0.25]))
    assert np.allclose(blended.matrices[0, 0], np.diag([1.5, 2, 2.5]))


def test_negated_quaternion_takes_the_short_way():
    base = PolarGradients.from_matrices(rotations_about_z(np.zeros((1, 1))))
    layer = PolarGradients.from_matrices(rotations_about_z(np.full((1, 1), 0.6)))
    negated = PolarGradients(layer.matrices, -layer.rotations)
    weights = np.array([0.5])
    short = blend_gradients(base, layer, weights).matrices
    assert np.allclose(blend_gradients(base, negated, weights).matrices, short)
    assert np.allclose(angle_about_z(short), 0.3)


def test_reflected_gradient_blends_through_a_flattened_face():
    base = PolarGradients.identity(1, 1)
    layer = PolarGradients.from_matrices(np.diag([1.0, 1.0, -1.0])[None, None])
    blended = blend_gradients(base, layer, np.array([0.5]))
    assert np.allclose(blended.matrices[0, 0], np.diag([1.0, 1.0, 0.0]))
    rotation, _ = PolarGradients.from_matrices(np.diag([1.0, 1.0, -1.0])[None, None]).polar_at([0])
    assert np.allclose(matrices_from_quaternions(rotation), np.eye(3))  # S took the flip


def test_compounding_onto_rest_pose_equals_blending_with_identity():
    layer = random_polar(2, 5, seed=3)
    weights = np.array([0.0, 0.2, 0.5, 0.9, 1.0])
    compounded = compound_gradients(PolarGradients.identity(2, 5), layer, weights)
    blended = blend_gradients(PolarGradients.identity(2, 5), layer, weights)
    assert np.allclose(compounded.matrices, blended.matrices, atol=1e-14)


def test_compounding_two_rotations_about_one_axis_adds_their_angles():
    base = PolarGradients(rotations_about_z(np.full((1, 3), 0.3)))
    layer = PolarGradients.from_matrices(rotations_about_z(np.full((1, 3), 0.5)))
    compounded = compound_gradients(base, layer, np.array([0.0, 0.5, 1.0])).matrices
    assert np.allclose(angle_about_z(compounded), [0.3, 0.55, 0.8])
    assert np.array_equal(compounded[:, 0], base.matrices[:, 0])


def test_compound_applies_the_layer_first_in_the_rest_frame():
    base = PolarGradients(rotations_about_z(np.full((1, 1), np.pi / 2)))
    stretch = np.diag([2.0, 1.0, 1.0])
    layer = PolarGradients.from_matrices(stretch[None, None])
    compounded = compound_gradients(base, layer, np.array([1.0])).matrices
    assert np.allclose(compounded[0, 0], base.matrices[0, 0] @ stretch)


@pytest.mark.parametrize("weights", [np.array([0.5, 0.5]), np.array([0.5, 1.5, 0.0])])
def test_bad_weights_are_rejected(weights):
    base, layer = random_polar(1, 3, seed=4), random_polar(1, 3, seed=5)
    with pytest.raises(InvalidInput, match="weight"):
        blend_gradients(base, layer, weights)
    with pytest.raises(InvalidInput, match="weight"):
        compound_gradients(base, layer, weights)


def test_mismatched_frames_are_rejected():
    with pytest.raises(InvalidInput, match="frames and faces"):
        blend_gradients(random_polar(2, 3, seed=6), random_polar(3, 3, seed=7), np.zeros(3))


def test_polar_factors_are_derived_where_they_were_not_stored():
    stored = random_polar(2, 4, seed=8)
    bare = PolarGradients(stored.matrices)
    faces = np.array([3, 1])
    for (q_a, s_a), (q_b, s_b) in [(stored.polar_at(faces), bare.polar_at(faces))]:
        assert np.allclose(np.abs(np.einsum("...i,...i", q_a, q_b)), 1.0)
        assert np.allclose(s_a, s_b, atol=1e-12)
        assert np.allclose(matrices_from_quaternions(q_a) @ s_a, stored.matrices[:, faces])


def test_layers_over_the_broadcast_rest_pose_match_an_explicit_identity_base():
    layer = random_polar(3, 6, seed=9)
    weights = np.array([0.0, 1.0, 0.5, 0.25, 1.0, 0.75])
    rest = PolarGradients.identity(3, 6)
    explicit = PolarGradients.from_matrices(np.array(rest.matrices, order="C"))
    assert rest.is_uniform() and not explicit.is_uniform()
    for combine in (blend_gradients, compound_gradients):
        fast, plain = combine(rest, layer, weights), combine(explicit, layer, weights)
        np.testing.assert_allclose(fast.matrices, plain.matrices, atol=1e-14)
        # C order: the transfer and the hashing read the result flat without a copy.
        assert fast.matrices.flags.c_contiguous


def test_layers_over_the_rest_pose_record_the_faces_they_move():
    layer = random_polar(3, 6, seed=9)
    weights = np.array([0.0, 1.0, 0.5, 0.0, 1.0, 0.75])
    rest = PolarGradients.identity(3, 6)
    for combine in (blend_gradients, compound_gradients):
        laid = combine(rest, layer, weights)
        np.testing.assert_array_equal(laid.moved, [1, 2, 4, 5])
        np.testing.assert_array_equal(laid.matrices[:, [0, 3]], np.broadcast_to(np.eye(3),
                                                                                (3, 2, 3, 3)))
        # A layer over that adds its faces; over gradients of unknown faces nothing is known.
        again = combine(laid, random_polar(3, 6, seed=3), np.array([0.5, 0, 0, 0, 0, 0]))
        np.testing.assert_array_equal(again.moved, [0, 1, 2, 4, 5])
        assert combine(random_polar(3, 6, seed=4), layer, weights).moved is None


@pytest.mark.parametrize("timing", [{"start": 2, "fade": 2}, {"wrap": "loop", "n_frames": 7},
                                    {"speed": 0.5}])
def test_faces_outside_the_moved_ones_rest_in_every_frame_whatever_the_timing(timing):
    layer = random_polar(4, 8, seed=5)
    weights = np.array([0.0, 0.3, 1.0, 0.0, 0.0, 0.6, 0.0, 1.0])
    laid = apply_layer(None, layer, weights, "blend", **timing)
    np.testing.assert_array_equal(laid.moved, [1, 2, 5, 7])
    still = np.setdiff1d(np.arange(8), laid.moved)
    np.testing.assert_array_equal(laid.matrices[:, still],
                                  np.broadcast_to(np.eye(3), (laid.n_frames, len(still), 3, 3)))
    over = apply_layer(laid, random_polar(3, 8, seed=6), np.eye(8)[0], "compound", start=1)
    np.testing.assert_array_equal(over.moved, [0, 1, 2, 5, 7])


@pytest.mark.parametrize("moved", [[2, 1], [0, 0], [-1], [6]])
def test_moved_faces_must_be_sorted_distinct_face_ids(moved):
    with pytest.raises(InvalidInput, match="moved faces"):
        PolarGradients(np.zeros((1, 6, 3, 3)), moved=np.array(moved))
