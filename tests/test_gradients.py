"""Deformation gradients, polar decomposition and quaternion kernels."""

from pathlib import Path

import numpy as np
import pytest
from synthetic import icosphere

from animsynth.nodes.kernels.errors import InvalidInput
from animsynth.nodes.kernels.gradients import PolarGradients, deformation_gradients, face_frames
from animsynth.nodes.kernels.rotations import (
    axis_angle_quaternions,
    matrices_from_quaternions,
    nearest_rotations,
    polar_decomposition,
    quaternions_from_matrices,
    slerp,
)

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"


def random_rotations(count: int, seed: int = 0) -> np.ndarray:
    q = np.random.default_rng(seed).normal(size=(count, 4))
    return matrices_from_quaternions(q)


def rotation_angle(rotations: np.ndarray) -> np.ndarray:
    trace = np.trace(rotations, axis1=-2, axis2=-1)
    return np.arccos(np.clip((trace - 1) / 2, -1, 1))


def assert_proper_rotations(r: np.ndarray) -> None:
    assert np.allclose(np.swapaxes(r, -1, -2) @ r, np.eye(3), atol=1e-12)
    assert np.allclose(np.linalg.det(r), 1.0, atol=1e-12)


# --- deformation gradients -------------------------------------------------


def test_similarity_transform_has_its_matrix_as_gradient_everywhere():
    mesh = icosphere(2)
    scaled_rotation = 2.5 * random_rotations(1, seed=3)[0]
    frames = (mesh.vertices @ scaled_rotation.T + [1.0, -2.0, 0.5])[None]
    gradients = deformation_gradients(mesh.vertices, mesh.faces, frames)
    assert gradients.shape == (1, mesh.n_faces, 3, 3)
    assert np.allclose(gradients, scaled_rotation, atol=1e-12)


def test_gradient_maps_rest_frame_onto_deformed_frame():
    mesh = icosphere(1)
    rng = np.random.default_rng(1)
    frames = mesh.vertices + 0.1 * rng.normal(size=(3,) + mesh.vertices.shape)
    gradients = deformation_gradients(mesh.vertices, mesh.faces, frames)
    rest = face_frames(mesh.vertices, mesh.faces)
    assert np.allclose(gradients @ rest, face_frames(frames, mesh.faces), atol=1e-12)


def test_degenerate_rest_face_gets_identity_and_no_nan():
    vertices = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [2, 0, 0.0]])
    faces = np.array([[0, 1, 2], [0, 1, 3]])  # the second face is a line
    frames = (2 * vertices)[None]
    gradients = deformation_gradients(vertices, faces, frames)
    assert np.isfinite(gradients).all()
    assert np.array_equal(gradients[0, 1], np.eye(3))
    assert np.allclose(gradients[0, 0], 2 * np.eye(3))


def test_gradients_reject_frames_of_another_mesh():
    mesh = icosphere(0)
    with pytest.raises(InvalidInput, match="expected"):
        deformation_gradients(mesh.vertices, mesh.faces, np.zeros((2, 5, 3)))


# --- quaternions -----------------------------------------------------------


def test_quaternion_of_quarter_turn_about_z_maps_x_to_y():
    q = axis_angle_quaternions(np.array([0, 0, 2.0]), np.pi / 2)
    assert np.allclose(q, [np.cos(np.pi / 4), 0, 0, np.sin(np.pi / 4)])
    assert np.allclose(matrices_from_quaternions(q) @ [1, 0, 0], [0, 1, 0])


def test_quaternion_matrix_round_trip_including_half_turns():
    rotations = np.concatenate(
        [random_rotations(500), matrices_from_quaternions(np.eye(4))]  # identity, half turns
    )
    q = quaternions_from_matrices(rotations)
    assert np.allclose(np.linalg.norm(q, axis=-1), 1.0)
    assert (q[:, 0] >= 0).all()
    assert np.allclose(matrices_from_quaternions(q), rotations, atol=1e-14)


def test_zero_rotation_axis_is_rejected():
    with pytest.raises(InvalidInput, match="zero length"):
        axis_angle_quaternions(np.zeros(3), 1.0)


def test_slerp_follows_the_arc_at_constant_speed():
    start = axis_angle_quaternions(np.array([0, 0, 1.0]), 0.2)
    end = axis_angle_quaternions(np.array([0, 0, 1.0]), 1.4)
    t = np.array([0.0, 0.25, 0.5, 1.0])
    q = slerp(start, end, t)
    assert np.allclose(q, axis_angle_quaternions(np.array([0, 0, 1.0]), 0.2 + 1.2 * t))


def test_slerp_takes_the_short_way_for_negated_end():
    start = axis_angle_quaternions(np.array([1.0, 2, 3]), 0.3)
    end = axis_angle_quaternions(np.array([1.0, 2, 3]), 1.1)
    short = matrices_from_quaternions(slerp(start, end, 0.5))
    flipped = matrices_from_quaternions(slerp(start, -end, 0.5))
    assert np.allclose(short, flipped)
    assert np.isclose(rotation_angle(short), 0.7)


def test_slerp_of_nearly_equal_rotations_is_finite_and_exact():
    axis = np.array([0.0, 1.0, 0.0])
    start = axis_angle_quaternions(axis, 0.5)
    end = axis_angle_quaternions(axis, 0.5 + 1e-9)
    q = slerp(start, end, 0.5)
    assert np.isfinite(q).all()
    assert np.allclose(q, axis_angle_quaternions(axis, 0.5 + 0.5e-9), atol=1e-15)
    assert np.allclose(slerp(start, start, 0.3), start, rtol=0, atol=3e-16)


# --- polar decomposition ---------------------------------------------------


def check_polar(matrices: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    q, s = polar_decomposition(matrices)
    r = matrices_from_quaternions(q)
    assert_proper_rotations(r)
    assert np.array_equal(s, np.swapaxes(s, -1, -2))
    scale = np.linalg.norm(matrices, axis=(-2, -1), keepdims=True)
    assert (np.abs(r @ s - matrices) <= 1e-13 * np.maximum(scale, 1e-300)).all()
    return r, s


def test_polar_of_stretched_rotation_recovers_both_factors():
    rotations = random_rotations(200, seed=5)
    rng = np.random.default_rng(6)
    basis = random_rotations(200, seed=7)
    stretch = basis @ (rng.uniform(0.2, 3.0, (200, 3))[:, :, None] * np.swapaxes(basis, -1, -2))
    r, s = check_polar(rotations @ stretch)
    assert np.allclose(r, rotations, atol=1e-12)
    assert np.allclose(s, stretch, atol=1e-12)


def test_polar_keeps_rotation_nearest_to_a_reflection():
    mirror = np.diag([1.0, 1.0, -1.0])
    rotation = random_rotations(1, seed=2)[0]
    r, s = check_polar(np.stack([mirror, rotation @ np.diag([3.0, 2.0, -0.5])]))
    assert np.allclose(r[0], np.eye(3))
    assert np.allclose(s[0], mirror)
    # the flipped direction is the one of smallest magnitude
    assert np.allclose(r[1], rotation)
    assert np.allclose(np.linalg.eigvalsh(s[1]), [-0.5, 2.0, 3.0])


def test_polar_of_singular_and_ill_conditioned_matrices():
    rng = np.random.default_rng(8)
    matrices = rng.normal(size=(300, 3, 3))
    matrices[:100, :, 2] = 0.0  # rank 2, like a collapsed triangle
    matrices[100:200, :, 0] *= 1e7
    matrices[200] = 0.0
    check_polar(matrices)


def test_polar_rotation_is_the_nearest_rotation_of_the_svd():
    matrices = np.random.default_rng(9).normal(size=(2000, 3, 3))
    u, _, vt = np.linalg.svd(matrices)
    sign = np.sign(np.linalg.det(u @ vt))
    u[:, :, 2] *= sign[:, None]
    assert np.allclose(nearest_rotations(matrices), u @ vt, atol=1e-10)
    q, s = polar_decomposition(matrices)
    positive = sign > 0
    assert (np.linalg.eigvalsh(s[positive]) > -1e-12).all()


def test_polar_gradients_identity_and_from_matrices_agree():
    identity = PolarGradients.identity(2, 5)
    decomposed = PolarGradients.from_matrices(np.broadcast_to(np.eye(3), (2, 5, 3, 3)))
    assert np.allclose(decomposed.rotations, identity.rotations)
    assert np.allclose(decomposed.polar_at(np.arange(5))[1], identity.matrices)
    picked = decomposed.take_frames(np.array([1, 1, 0]))
    assert picked.n_frames == 3 and picked.n_faces == 5


def test_polar_gradients_reject_inconsistent_shapes():
    with pytest.raises(InvalidInput, match="expected"):
        PolarGradients(np.zeros((2, 5, 3, 3)), np.zeros((2, 4, 4)))


@pytest.mark.slow
def test_polar_of_horse_gallop_gradients_reconstructs_them():
    path = DATA / "gallop" / "horse-gallop.npz"
    if not path.exists():
        pytest.skip(f"real data not found at {path} (../shared/data beside the repo)")
    data = np.load(path)
    gradients = deformation_gradients(
        data["reference"].astype(float), data["faces"].astype(np.int64), data["frames"][:8]
    )
    polar = PolarGradients.from_matrices(gradients)
    rotations, stretches = polar.polar_at(np.arange(polar.n_faces))
    r = matrices_from_quaternions(rotations)
    assert_proper_rotations(r)
    assert np.allclose(r @ stretches, gradients, atol=1e-12)


def test_moved_gradients_read_as_the_whole_field_and_are_kept_compact():
    from animsynth.graph.hashing import content_hash
    from animsynth.graph.values import decode, encode, nbytes
    from animsynth.nodes.kernels.gradients import MovedGradients, whole

    moved_matrices = np.random.default_rng(3).normal(size=(2, 2, 3, 3))
    field = MovedGradients(moved_matrices, np.array([1, 3]), 5)
    assert (field.n_frames, field.n_faces) == (2, 5)
    np.testing.assert_array_equal(field.matrices[:, [1, 3]], moved_matrices)
    np.testing.assert_array_equal(field.matrices[:, [0, 2, 4]], np.broadcast_to(np.eye(3), (2, 3, 3, 3)))
    made = whole(field)
    assert type(made) is PolarGradients and whole(made) is made
    np.testing.assert_array_equal(made.matrices, field.matrices)
    np.testing.assert_array_equal(made.moved, [1, 3])
    one = field.take_frames(np.array([1]))
    assert isinstance(one, MovedGradients)
    np.testing.assert_array_equal(one.moved_matrices, moved_matrices[1:])
    # Hashed, sized and stored by what it keeps: the moved faces.
    assert nbytes(field) < nbytes(made)
    arrays = {}
    back = decode(encode(field, arrays), arrays)
    assert isinstance(back, MovedGradients) and content_hash(back) == content_hash(field)
    assert content_hash(field) != content_hash(MovedGradients(moved_matrices, np.array([1, 2]), 5))
    with pytest.raises(InvalidInput, match="one matrix per moved face"):
        MovedGradients(moved_matrices, np.array([1]), 5)
    with pytest.raises(InvalidInput, match="sorted, distinct face ids below 5"):
        MovedGradients(moved_matrices, np.array([3, 1]), 5)
