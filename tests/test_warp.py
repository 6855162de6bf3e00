import numpy as np
import pytest
from scipy.spatial import cKDTree
from synthetic import bending_tube, face_like

from animsynth.nodes.errors import InvalidInput
from animsynth.nodes.mesh import bounding_box_diagonal
from animsynth.nodes.warp import least_squares_mesh, mean_value_laplacian, warp_meshes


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
