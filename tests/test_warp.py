import numpy as np
import pytest
from scipy.spatial import cKDTree
from synthetic import bending_tube, face_like

from animsynth.nodes.kernels.errors import InvalidInput
from animsynth.nodes.kernels.mesh import bounding_box_diagonal
from animsynth.nodes.kernels.warp import (
    collapse_ratios,
    crowded_marker_pairs,
    facing_neighbours,
    least_squares_mesh,
    mean_value_laplacian,
    warp_meshes,
    warp_warnings,
)
from animsynth.nodes.steps.warp import Warp


def test_mean_value_weights_of_equilateral_triangle():
    vertices = np.array([[0.0, 0, 0], [1, 0, 0], [0.5, np.sqrt(3) / 2, 0]])
    laplacian = mean_value_laplacian(vertices, np.array([[0, 1, 2]])).toarray()
    # One face per edge: tan(30 deg) / 1 off the diagonal, minus their sum on it.
    t = np.tan(np.pi / 6)
    np.testing.assert_allclose(laplacian, t * (np.ones((3, 3)) - 3 * np.eye(3)), atol=1e-12)


def test_mean_value_laplacian_reproduces_planes_at_interior_vertices():
    # Mean-value coordinates have linear precision: L annihilates a plane at an
    # interior vertex, for any (irregular) star around it.
    angles = np.sort(np.array([0.1, 1.0, 1.9, 2.5, 3.6, 4.4, 5.5]))
    radii = np.array([1.0, 0.7, 1.3, 0.9, 1.1, 0.6, 1.2])
    ring = np.stack([radii * np.cos(angles), radii * np.sin(angles), np.zeros(7)], 1)
    tilt = np.array([[1, 0, 0], [0, 0.8, 0.6], [0, -0.6, 0.8]])
    vertices = np.concatenate([[[0.1, -0.05, 0.0]], ring]) @ tilt
    faces = np.stack([np.zeros(7, int), 1 + np.arange(7), 1 + (np.arange(1, 8) % 7)], 1)
    laplacian = mean_value_laplacian(vertices, faces)
    np.testing.assert_allclose((laplacian @ vertices)[0], 0, atol=1e-12)
    np.testing.assert_allclose(np.asarray(laplacian.sum(axis=1)).ravel(), 0, atol=1e-12)


def test_markers_on_every_vertex_reproduce_the_mesh_as_weight_grows():
    mesh = face_like(subdivisions=3).mesh
    everything = np.arange(mesh.n_vertices)
    diagonal = bounding_box_diagonal(mesh.vertices)

    def error(weight):
        result = least_squares_mesh(mesh.vertices, mesh.faces, everything, mesh.vertices, weight)
        return np.abs(result - mesh.vertices).max() / diagonal

    # The soft constraints leave a residual of order |L^T L V| / w.
    assert error(1e4) < 0.02
    assert error(1e8) < 1e-5
    assert error(1e6) < error(1e4) / 50


def test_similar_copies_warp_to_the_same_shape():
    # L is built on unit-diagonal meshes, so a scaled and shifted copy of the
    # source has the same Laplacian and, with the same markers, the same warp.
    source = bending_tube().animation.reference
    target = 3.0 * source.vertices + np.array([10.0, -2.0, 5.0])
    markers = np.stack([np.arange(0, source.n_vertices, 37)] * 2, axis=1)
    source_warped, target_warped = warp_meshes(source.vertices, source.faces, target, source.faces, markers)
    np.testing.assert_allclose(source_warped, target_warped, atol=1e-9 * bounding_box_diagonal(target))
    held = np.linalg.norm(target_warped[markers[:, 1]] - target[markers[:, 1]], axis=1)
    assert held.max() < 0.02 * bounding_box_diagonal(target)


def test_warp_of_scaled_inputs_is_scaled_warp():
    tube = bending_tube()
    source = tube.animation.reference
    target = face_like(subdivisions=3).mesh
    markers = np.array([[0, 0], [500, 100], [985, 400], [200, 600], [700, 300], [984, 641]])
    for refine in (False, True):
        plain = warp_meshes(source.vertices, source.faces, target.vertices, target.faces, markers,
                            refine=refine)
        scaled = warp_meshes(
            1000 * source.vertices, source.faces, 1000 * target.vertices, target.faces, markers, refine=refine
        )
        for a, b in zip(plain, scaled):
            np.testing.assert_allclose(b, 1000 * a, rtol=1e-6, atol=1e-6 * 1000)


def test_surface_fit_brings_source_closer_to_target_surface():
    tube = bending_tube()
    source = tube.animation.reference
    bent = tube.animation.frames[-1]
    markers = np.stack([np.arange(0, source.n_vertices, 97)] * 2, axis=1)

    def gap(refine):
        source_warped, target_warped = warp_meshes(
            source.vertices, source.faces, bent, source.faces, markers, refine=refine
        )
        assert np.isfinite(source_warped).all()
        return cKDTree(target_warped).query(source_warped)[0].mean()

    assert gap(True) < 0.8 * gap(False)


def test_degenerate_face_and_unreferenced_vertex_give_no_nan():
    mesh = face_like(subdivisions=2).mesh
    vertices = np.concatenate([mesh.vertices, [[5.0, 5, 5]]])
    # A zero-area face on three existing vertices' positions repeated.
    faces = np.concatenate([mesh.faces, [[0, 0, 1]]])
    markers = np.array([[0, 0], [10, 10], [50, 50], [len(vertices) - 1, 3]])
    result = warp_meshes(vertices, faces, mesh.vertices, mesh.faces, markers)[0]
    assert np.isfinite(result).all()
    unmarked = warp_meshes(vertices, faces, mesh.vertices, mesh.faces, markers[:3])[0]
    assert np.isfinite(unmarked).all()


def test_piece_without_marker_is_rejected():
    tube = bending_tube().animation.reference
    vertices = np.concatenate([tube.vertices, tube.vertices + 10])
    faces = np.concatenate([tube.faces, tube.faces + tube.n_vertices])
    with pytest.raises(InvalidInput, match="no marker"):
        least_squares_mesh(vertices, faces, np.array([0]), vertices[:1])


def test_markers_out_of_range_are_rejected():
    tube = bending_tube().animation.reference
    with pytest.raises(InvalidInput, match="target vertex 99999"):
        warp_meshes(tube.vertices, tube.faces, tube.vertices, tube.faces, np.array([[0, 99999]]))


def test_refinement_is_the_default_of_node_and_kernel():
    # Measured on horse -> camel: 1.43% instead of 1.57% of the diagonal with 107
    # markers, 1.72% instead of 2.42% with 17 (tests/test_horse_camel.py).
    assert Warp.params["refine"].default is True
    tube = bending_tube()
    source = tube.animation.reference
    bent = tube.animation.frames[-1]
    markers = np.stack([np.arange(0, source.n_vertices, 97)] * 2, axis=1)
    default = warp_meshes(source.vertices, source.faces, bent, source.faces, markers)
    refined = warp_meshes(source.vertices, source.faces, bent, source.faces, markers, refine=True)
    np.testing.assert_array_equal(default[0], refined[0])


def test_markers_crowded_on_one_mesh_but_spread_on_the_other_are_named():
    mesh = face_like(subdivisions=3).mesh
    edge = np.linalg.norm(mesh.vertices[mesh.faces[:, 0]] - mesh.vertices[mesh.faces[:, 1]], axis=1)
    # Two adjacent source vertices paired with two target vertices far apart.
    a, b = mesh.faces[0, 0], mesh.faces[0, 1]
    far = int(np.argmax(np.linalg.norm(mesh.vertices - mesh.vertices[a], axis=1)))
    spread = np.array([[a, a], [b, far], [far, b]])
    found = crowded_marker_pairs(mesh.vertices, mesh.faces, mesh.vertices, mesh.faces, spread)
    # Rows 0 and 1 are neighbours on the source, rows 0 and 2 on the target.
    assert [(first, second, side) for first, second, side, _, _ in found] == [
        (0, 1, "source"), (0, 2, "target")]
    assert found[0][3] < 2 and found[0][4] > 10
    message = warp_warnings(mesh.vertices, mesh.faces, mesh.vertices, mesh.faces, spread,
                            mesh.vertices, mesh.vertices)
    assert len(message) == 1 and message[0].startswith("2 marker pair(s) crowded on one mesh")
    assert f"markers 0 and 1 (source vertices {a} and {b}:" in message[0]
    assert f"markers 0 and 2 (target vertices {a} and {b}:" in message[0]
    # The same two neighbours on both meshes, and a repeated row, are fine.
    consistent = np.array([[a, a], [b, b], [b, b], [far, far]])
    assert crowded_marker_pairs(mesh.vertices, mesh.faces, mesh.vertices, mesh.faces, consistent) == []
    assert edge.min() > 0


def test_a_collapsed_warp_is_reported_with_the_mesh_and_its_area_ratio():
    mesh = face_like(subdivisions=3).mesh
    shrunk = 0.1 * (mesh.vertices - mesh.vertices.mean(axis=0))
    ratios = collapse_ratios(shrunk, mesh.faces, mesh.vertices, mesh.vertices, mesh.faces)
    np.testing.assert_allclose([ratios["source"], ratios["target"]], [0.01, 1.0])
    markers = np.array([[0, 0], [300, 300]])
    messages = warp_warnings(mesh.vertices, mesh.faces, mesh.vertices, mesh.faces, markers,
                             shrunk, mesh.vertices)
    assert messages == ["the warped source collapsed: its surface area is 0.01 times the "
                        "target's (thin sheets and threads match faces poorly); add markers, "
                        "e.g. at the ends of limbs, ears and tail"]
    assert warp_warnings(mesh.vertices, mesh.faces, mesh.vertices, mesh.faces, markers,
                         mesh.vertices, mesh.vertices) == []


@pytest.mark.parametrize("k", [1, 2, 8])
def test_facing_neighbours_are_the_first_facing_of_the_k_nearest_ties_included(k):
    rng = np.random.default_rng(3)
    # Tree points on a coarse lattice, some twice with opposite normals: ties for the nearest.
    lattice = rng.integers(0, 6, size=(400, 3)).astype(float)
    tree_points = np.concatenate([lattice, lattice[:100]])
    tree_normals = rng.normal(size=(len(tree_points), 3))
    tree_normals[400:] = -tree_normals[:100]
    points = np.concatenate([rng.uniform(0, 5, size=(300, 3)), lattice[:50]])
    normals = rng.normal(size=(len(points), 3))
    tree = cKDTree(tree_points)
    _, candidates = tree.query(points, k=k)
    candidates = candidates.reshape(len(points), -1)
    facing = np.einsum("ij,ikj->ik", normals, tree_normals[candidates]) > 0
    expected = np.where(facing.any(axis=1),
                        candidates[np.arange(len(points)), np.argmax(facing, axis=1)], -1)
    found = facing_neighbours(tree, points, normals, tree_normals, k)
    np.testing.assert_array_equal(found, expected)
    assert (found == -1).any() and (found >= 0).any()
