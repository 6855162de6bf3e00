"""Pose modification (section 3.2.4): per-face rotations and the one-frame re-solve."""

import numpy as np
import pytest
from synthetic import capped_tube, smoothstep

from animsynth.nodes.kernels import transfer
from animsynth.nodes.kernels.errors import InvalidInput
from animsynth.nodes.kernels.pose import pose_rotations, posed_gradients, solve_posed_frame
from animsynth.nodes.kernels.rotations import matrices_from_quaternions
from animsynth.nodes.kernels.transfer import DeformationTransfer

Z = np.array([0.0, 0.0, 1.0])


def test_selected_faces_get_the_whole_rotation_flexible_ones_a_share():
    weights = np.array([1.0, 0.5, 0.0])
    r = matrices_from_quaternions(pose_rotations(weights, 2 * Z, np.pi / 3))
    angles = np.arctan2(r[:, 1, 0], r[:, 0, 0])
    assert np.allclose(angles, [np.pi / 3, np.pi / 6, 0.0])
    assert np.allclose(r[:, 2], [0, 0, 1])  # about z


def test_axis_in_view_coordinates_is_turned_into_world_coordinates():
    # the view looks along world -x: its z (towards the viewer) is world +x
    view = np.array([[0.0, 0, 1], [1, 0, 0], [0, 1, 0]])
    r = matrices_from_quaternions(pose_rotations(np.ones(1), Z, np.pi / 2, view))[0]
    assert np.allclose(r @ [1, 0, 0], [1, 0, 0])  # world x is the axis
    assert np.allclose(r @ [0, 1, 0], [0, 0, 1])


@pytest.mark.parametrize(
    "view", [2 * np.eye(3), np.diag([1.0, 1.0, -1.0]), np.eye(2)]
)
def test_a_view_that_is_not_a_rotation_is_rejected(view):
    with pytest.raises(InvalidInput, match="rotation"):
        pose_rotations(np.ones(2), Z, 0.1, view)


def test_pose_weights_outside_unit_interval_are_rejected():
    with pytest.raises(InvalidInput, match=r"\[0, 1\]"):
        pose_rotations(np.array([0.5, 1.2]), Z, 0.1)


def test_posed_gradients_multiply_the_rotation_on_the_right():
    rng = np.random.default_rng(0)
    gradients = rng.normal(size=(2, 4, 3, 3))
    rotations = pose_rotations(np.linspace(0, 1, 4), np.array([1.0, 2, 3]), 0.7)
    expected = gradients @ matrices_from_quaternions(rotations)
    assert np.allclose(posed_gradients(gradients, rotations), expected)
    with pytest.raises(InvalidInput, match="match"):
        posed_gradients(gradients, rotations[:3])


def tube_with_rotated_right_half(angle: float):
    mesh = capped_tube(length=4.0, n_along=24, n_around=12)
    x = mesh.vertices[:, 0]
    left_end = int(np.flatnonzero(x == x.min())[0])
    centroid_x = mesh.vertices[mesh.faces, 0].mean(axis=1)
    weights = smoothstep((centroid_x + 0.5) / 1.0)  # 0 left of -0.5, 1 right of 0.5
    rotations = pose_rotations(weights, Z, angle)
    solver = DeformationTransfer(mesh.vertices, mesh.faces, anchors=np.array([left_end]))
    rest = np.broadcast_to(np.eye(3), (mesh.n_faces, 3, 3))
    return mesh, solve_posed_frame(solver, rest, rotations)


def test_rotating_one_part_moves_it_and_not_the_far_side():
    mesh, posed = tube_with_rotated_right_half(np.radians(30))
    x = mesh.vertices[:, 0]
    moved = np.linalg.norm(posed - mesh.vertices, axis=1)
    right = x > 1.0
    # the far side stays put (least squares leaks a little across the joint)
    assert moved[x < -1.0].max() < 0.02 * moved[right].max()
    assert moved[right].min() > 0.5
    # the right part keeps its shape and turns by 30 degrees about z
    ring_a = posed[np.isclose(x, x[right].min())].mean(axis=0)
    ring_b = posed[np.isclose(x, x.max()) & (np.abs(mesh.vertices[:, 1]) > 0)].mean(axis=0)
    direction = ring_b - ring_a
    assert np.isclose(np.degrees(np.arctan2(direction[1], direction[0])), 30.0, atol=0.5)
    assert np.isclose(np.linalg.norm(direction), x.max() - x[right].min(), rtol=1e-2)
    assert np.abs(posed[right, 2] - mesh.vertices[right, 2]).max() < 1e-3


def test_re_solving_pose_edits_reuses_the_factorization(monkeypatch):
    factorizations = []
    real_solver = transfer.BatchCholesky

    def counting_solver(matrix):
        factorizations.append(matrix.shape[0])
        return real_solver(matrix)

    monkeypatch.setattr(transfer, "BatchCholesky", counting_solver)
    mesh = capped_tube(n_along=8, n_around=8)
    solver = DeformationTransfer(mesh.vertices, mesh.faces)
    rest = np.broadcast_to(np.eye(3), (mesh.n_faces, 3, 3))
    weights = (mesh.vertices[mesh.faces, 0].mean(axis=1) > 0).astype(float)
    first = solve_posed_frame(solver, rest, pose_rotations(weights, Z, 0.2))
    second = solve_posed_frame(solver, rest, pose_rotations(weights, Z, 0.4))
    assert len(factorizations) == 1
    assert not np.allclose(first, second)
