"""Deformation transfer (Eq. 6): the vertex-only least-squares solve."""

from pathlib import Path

import numpy as np
import pytest
from synthetic import bending_tube, icosphere

from animsynth.nodes.kernels.errors import InvalidInput
from animsynth.nodes.kernels.gradients import deformation_gradients
from animsynth.nodes.kernels.mesh import bounding_box_diagonal, vertex_components
from animsynth.nodes.kernels.transfer import (
    DeformationTransfer,
    default_anchors,
    frame_solver,
    gradient_operator,
)

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"


def self_transfer_error(vertices, faces, frames, anchors=None) -> float:
    """Largest vertex error, over the bbox diagonal, of transferring frames onto their own mesh."""
    solver = DeformationTransfer(vertices, faces, anchors)
    gradients = deformation_gradients(vertices, faces, frames)
    result = solver.solve(gradients, frames[:, solver.anchors])
    return float(np.abs(result - frames).max() / bounding_box_diagonal(vertices))


def test_gradient_operator_maps_deformed_vertices_to_in_plane_gradient():
    mesh = icosphere(1)
    rng = np.random.default_rng(0)
    deformed = mesh.vertices + 0.2 * rng.normal(size=mesh.vertices.shape)
    stacked = gradient_operator(mesh.vertices, mesh.faces) @ deformed  # (3 m, 3)
    gradients = np.swapaxes(stacked.reshape(-1, 3, 3), -1, -2)
    v = mesh.vertices[mesh.faces]
    w = deformed[mesh.faces]
    rest_edges = np.stack([v[:, 1] - v[:, 0], v[:, 2] - v[:, 0]], axis=-1)
    deformed_edges = np.stack([w[:, 1] - w[:, 0], w[:, 2] - w[:, 0]], axis=-1)
    assert np.allclose(gradients @ rest_edges, deformed_edges, atol=1e-12)
    normals = np.cross(rest_edges[..., 0], rest_edges[..., 1])
    assert np.allclose(np.einsum("mij,mj->mi", gradients, normals), 0, atol=1e-12)


def test_transfer_onto_own_reference_reproduces_every_frame():
    tube = bending_tube(n_frames=5, n_along=16, n_around=10)
    mesh, frames = tube.animation.reference, tube.animation.frames
    assert self_transfer_error(mesh.vertices, mesh.faces, frames) <= 1e-9


def test_transfer_scales_with_the_mesh():
    tube = bending_tube(n_frames=3, n_along=12, n_around=8)
    mesh, frames = tube.animation.reference, tube.animation.frames
    gradients = deformation_gradients(mesh.vertices, mesh.faces, frames)
    gradients[:, ::7] = np.diag([1.3, 0.7, 1.0])  # not reproducible exactly
    small = DeformationTransfer(mesh.vertices, mesh.faces).solve(gradients)
    big = DeformationTransfer(1000 * mesh.vertices, mesh.faces).solve(gradients)
    assert np.allclose(big, 1000 * small, rtol=0, atol=1e-9 * 1000)


def test_identity_gradients_give_the_reference_back():
    mesh = icosphere(2)
    solver = DeformationTransfer(mesh.vertices, mesh.faces)
    result = solver.solve(np.broadcast_to(np.eye(3), (2, mesh.n_faces, 3, 3)))
    assert np.allclose(result, mesh.vertices, atol=1e-12)


def test_anchors_are_placed_exactly_and_translate_the_result():
    mesh = icosphere(2)
    solver = DeformationTransfer(mesh.vertices, mesh.faces, anchors=np.array([7]))
    shift = np.array([[0.5, -1.0, 2.0]])
    result = solver.solve(np.broadcast_to(np.eye(3), (1, mesh.n_faces, 3, 3)),
                          mesh.vertices[[7]] + shift)
    assert np.allclose(result[0], mesh.vertices + shift, atol=1e-12)


def test_degenerate_target_face_gets_no_weight_and_no_nan():
    tube = bending_tube(n_frames=2, n_along=10, n_around=8)
    mesh, frames = tube.animation.reference, tube.animation.frames
    # a zero-area sliver on an existing edge and a duplicate (unreferenced) vertex
    n = mesh.n_vertices
    vertices = np.concatenate([mesh.vertices, mesh.vertices[[0]]])
    faces = np.concatenate([mesh.faces, [[mesh.faces[0, 0], mesh.faces[0, 1], n]]])
    frames = np.concatenate([frames, frames[:, [0]]], axis=1)
    solver = DeformationTransfer(vertices, faces)
    gradients = deformation_gradients(vertices, faces, frames)
    gradients[:, -1] = 1e6  # must not matter
    result = solver.solve(gradients, frames[:, solver.anchors])
    assert np.isfinite(result).all()
    assert np.abs(result[:, :n] - frames[:, :n]).max() <= 1e-9 * bounding_box_diagonal(vertices)
    assert np.array_equal(result[:, n], np.broadcast_to(vertices[n], (2, 3)))


def test_unreferenced_vertex_keeps_its_reference_position():
    mesh = icosphere(1)
    vertices = np.concatenate([mesh.vertices, [[5.0, 5.0, 5.0]]])
    solver = DeformationTransfer(vertices, mesh.faces)
    result = solver.solve(np.broadcast_to(2 * np.eye(3), (1, mesh.n_faces, 3, 3)))
    assert np.array_equal(result[0, -1], [5.0, 5.0, 5.0])


def two_spheres():
    mesh = icosphere(1)
    vertices = np.concatenate([mesh.vertices, mesh.vertices + [3.0, 0.0, 0.0]])
    faces = np.concatenate([mesh.faces, mesh.faces + mesh.n_vertices])
    return vertices, faces


def test_every_connected_component_gets_a_default_anchor_nearest_its_centroid():
    vertices, faces = two_spheres()
    count, labels = vertex_components(len(vertices), faces)
    assert count == 2
    anchors = default_anchors(vertices, faces)
    assert sorted(labels[anchors]) == [0, 1]
    for component, centre in ((0, [0.0, 0, 0]), (1, [3.0, 0, 0])):
        distance = np.linalg.norm(vertices - centre, axis=1)
        anchor = anchors[labels[anchors] == component][0]
        assert np.isclose(distance[anchor], distance[labels == component].min())


def test_components_move_independently_with_their_anchors():
    vertices, faces = two_spheres()
    rng = np.random.default_rng(2)
    frames = vertices + 0.05 * rng.normal(size=(3,) + vertices.shape)
    frames[:, len(vertices) // 2:] += [0.0, 4.0, 0.0]
    assert self_transfer_error(vertices, faces, frames) <= 1e-9


def test_a_component_without_anchor_is_rejected():
    vertices, faces = two_spheres()
    with pytest.raises(InvalidInput, match="1 of 2 connected components have no anchor"):
        DeformationTransfer(vertices, faces, anchors=np.array([0]))


@pytest.mark.parametrize(
    "anchors, message",
    [([], "no anchor"), ([10_000], "out of range"), ([3, 3], "repeated")],
)
def test_unusable_anchors_are_rejected(anchors, message):
    mesh = icosphere(1)
    with pytest.raises(InvalidInput, match=message):
        DeformationTransfer(mesh.vertices, mesh.faces, anchors=np.array(anchors, dtype=int))


def test_gradients_of_another_mesh_are_rejected():
    mesh = icosphere(1)
    solver = DeformationTransfer(mesh.vertices, mesh.faces)
    with pytest.raises(InvalidInput, match="expected"):
        solver.solve(np.zeros((1, mesh.n_faces + 1, 3, 3)))
    bad = np.broadcast_to(np.eye(3), (1, mesh.n_faces, 3, 3)).copy()
    bad[0, 0, 0, 0] = np.nan
    with pytest.raises(InvalidInput, match="NaN"):
        solver.solve(bad)


@pytest.mark.slow
def test_transfer_reproduces_horse_gallop_onto_itself():
    path = DATA / "gallop" / "horse-gallop.npz"
    if not path.exists():
        pytest.skip(f"real data not found at {path} (../shared/data beside the repo)")
    data = np.load(path)
    vertices = data["reference"].astype(np.float64)
    faces = data["faces"].astype(np.int64)
    frames = data["frames"].astype(np.float64)
    assert self_transfer_error(vertices, faces, frames) <= 1e-6


def tube_problem():
    """The bending tube's frames, gradients and a solver; the tube's left half is 'kept'."""
    tube = bending_tube(n_frames=4, n_along=16, n_around=10)
    mesh, frames = tube.animation.reference, tube.animation.frames
    solver = DeformationTransfer(mesh.vertices, mesh.faces)
    return tube, frames, solver, deformation_gradients(mesh.vertices, mesh.faces, frames)


def test_kept_faces_stay_exactly_at_the_base_and_the_rest_is_solved():
    tube, frames, solver, gradients = tube_problem()
    base = solver.solve(gradients)
    changed = gradients.copy()
    changed[:, tube.right] = changed[:, tube.right] @ np.diag([1.0, 1.4, 1.0])  # a layer
    kept = ~(tube.right | tube.band)
    result = solver.solve_region(changed, base, kept)
    held = np.unique(tube.animation.reference.faces[kept])
    np.testing.assert_array_equal(result[:, held], base[:, held])
    # Over the whole mesh, the same change moves the kept half too.
    everywhere = solver.solve(changed)
    assert np.abs(everywhere[:, held] - base[:, held]).max() > 1e-3
    tip = int(np.argmax(tube.animation.reference.vertices[:, 0]))
    assert np.abs(result[:, tip] - base[:, tip]).max() > 1e-2  # the layer is there


def test_a_region_reproduces_frames_whose_gradients_agree_with_the_base():
    tube, frames, solver, gradients = tube_problem()
    result = solver.solve_region(gradients, frames, ~tube.right)
    assert np.abs(result - frames).max() <= 1e-9 * bounding_box_diagonal(frames[0])


def test_a_region_is_factored_once_and_reused():
    tube, frames, solver, gradients = tube_problem()
    assert solver.factorizations == 1
    for _ in range(2):
        solver.solve_region(gradients, frames, tube.left)
    assert solver.factorizations == 2
    solver.solve_region(gradients, frames, tube.right)
    solver.solve_region(gradients, frames, tube.left)
    assert solver.factorizations == 3
    # Nothing kept: the full system and its anchors, at the base's positions.
    result = solver.solve_region(gradients, frames, np.zeros(len(tube.left), bool))
    assert solver.factorizations == 3
    assert np.abs(result - frames).max() <= 1e-9 * bounding_box_diagonal(frames[0])


def test_a_component_without_kept_faces_keeps_its_anchor_at_the_base():
    vertices, faces = two_spheres()
    rng = np.random.default_rng(5)
    frames = vertices + 0.05 * rng.normal(size=(2,) + vertices.shape)
    solver = DeformationTransfer(vertices, faces)
    gradients = deformation_gradients(vertices, faces, frames)
    kept = np.zeros(len(faces), bool)
    kept[: len(faces) // 2] = True  # the first sphere only
    result = solver.solve_region(gradients, frames, kept)
    assert np.isfinite(result).all()
    assert np.abs(result - frames).max() <= 1e-9 * bounding_box_diagonal(vertices)


def test_a_base_that_does_not_fit_is_rejected():
    tube, frames, solver, gradients = tube_problem()
    with pytest.raises(InvalidInput, match="base animation has shape"):
        solver.solve_region(gradients, frames[:2], tube.left)
    with pytest.raises(InvalidInput, match="kept faces have shape"):
        solver.solve_region(gradients, frames, tube.left[:-1])


def test_transfer_inputs_that_do_not_fit_together_are_rejected():
    tube, frames, solver, _ = tube_problem()
    animation = tube.animation
    weights = [tube.right.astype(float)]
    cases = [({"base": animation}, "needs the layers' blending weights"),
             ({"base": animation, "layer_weights": weights, "source": animation,
               "root_motion": True}, "give the base its root motion"),
             ({"root_motion": True}, "connect it to the transfer's 'source' input"),
             ({"base": animation, "layer_weights": [np.zeros(3)]}, "one value per target face")]
    for inputs, message in cases:
        with pytest.raises(InvalidInput, match=message):
            frame_solver(solver, animation.n_frames, **inputs)


def test_layer_weights_without_a_base_keep_the_untouched_faces_at_rest():
    tube, frames, solver, gradients = tube_problem()
    solve = frame_solver(solver, len(gradients), layer_weights=[tube.right.astype(float)])
    solved = solve(gradients, np.arange(len(gradients)))
    mesh = tube.animation.reference
    kept = np.unique(mesh.faces[~tube.right])
    np.testing.assert_array_equal(solved[:, kept], np.broadcast_to(
        mesh.vertices[kept], solved[:, kept].shape))
    assert np.abs(solved - mesh.vertices).max() > 1e-3  # the touched faces moved


def test_a_solve_from_the_moved_faces_alone_equals_the_whole_solve():
    tube, frames, solver, gradients = tube_problem()
    moved = np.flatnonzero(tube.right)[::3]  # a sixth of the faces
    rest_elsewhere = np.broadcast_to(np.eye(3), gradients.shape).copy()
    rest_elsewhere[:, moved] = gradients[:, moved]
    diagonal = bounding_box_diagonal(frames[0])
    whole = solver.solve(rest_elsewhere)
    assert np.abs(whole - tube.animation.reference.vertices).max() > 1e-3 * diagonal
    np.testing.assert_allclose(solver.solve(rest_elsewhere, moved=moved), whole,
                               rtol=0, atol=1e-12 * diagonal)
    more = np.union1d(moved, np.flatnonzero(tube.left)[:5])  # a superset is as good
    for _ in range(2):  # one frame: the whole product for new moved faces, theirs after
        np.testing.assert_allclose(solver.solve(rest_elsewhere[2:3], moved=more),
                                   solver.solve(rest_elsewhere[2:3]), rtol=0,
                                   atol=1e-12 * diagonal)
    kept = ~(tube.right | tube.band)
    np.testing.assert_allclose(solver.solve_region(rest_elsewhere, frames, kept, moved),
                               solver.solve_region(rest_elsewhere, frames, kept),
                               rtol=0, atol=1e-12 * diagonal)
    rest_elsewhere[1, moved[3], 0, 0] = np.nan
    with pytest.raises(InvalidInput, match="NaN"):
        solver.solve(rest_elsewhere, moved=moved)
    with pytest.raises(InvalidInput, match="moved faces"):
        solver.solve(gradients, moved=np.array([solver.n_faces]))


@pytest.mark.parametrize("most_runs", [0, 1, 10**6])
def test_solved_vertices_land_in_place_by_runs_or_by_index(monkeypatch, most_runs):
    # Free vertices are written run by run where they come in few runs of consecutive
    # ids, by one indexed assignment a frame otherwise: both give the same frames.
    from animsynth.nodes.kernels import transfer

    tube, frames, _, gradients = tube_problem()
    reference = DeformationTransfer(tube.animation.reference.vertices,
                                    tube.animation.reference.faces)
    expected = reference.solve(gradients), reference.solve_region(gradients, frames, ~tube.right)
    monkeypatch.setattr(transfer, "_MOST_RUNS", most_runs)
    solver = DeformationTransfer(tube.animation.reference.vertices, tube.animation.reference.faces)
    assert (solver._system._runs is None) == (most_runs < 2)
    np.testing.assert_array_equal(solver.solve(gradients), expected[0])
    np.testing.assert_array_equal(solver.solve_region(gradients, frames, ~tube.right), expected[1])
