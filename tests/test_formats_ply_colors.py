"""What save_mesh writes: a PLY with face and vertex colours for a field, read by Open3D and
plyfile; and the OBJ of a reference mesh (as the demo writes beside its point caches)."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

import animsynth.nodes.steps  # noqa: F401  (registers the node types)
from animsynth.graph import Graph
from animsynth.nodes.formats import read_mesh, write_mesh
from animsynth.nodes.formats.ply import vertex_average
from animsynth.nodes.kernels.errors import InvalidInput
from animsynth.nodes.kernels.mesh import Mesh, face_areas
from animsynth.nodes.kernels.raycast import open3d_module
from animsynth.nodes.kernels.shading import blue_to_red
from animsynth.runtime import Session


@pytest.fixture(scope="module")
def indicator_ply(tmp_path_factory):
    """A bird's indicator field saved by a save_mesh node, and what the graph computed."""
    folder = tmp_path_factory.mktemp("ply")
    g = Graph(folder)
    bird = g.add("bird", "creature", kind="bird", motion="flap", triangles=2000, frames=8)
    gradients = g.add("gradients", "gradients", animation=bird)
    field = g.add("indicator", "indicator", mesh=bird["mesh"], gradients=gradients)
    g.add("save", "save_mesh", mesh=bird["mesh"], field=field, path="indicator.ply")
    g.add("save_obj", "save_mesh", mesh=bird["mesh"], path="bird-reference.obj")
    result = Session(g, cache_dir=False).run()
    assert result.ok
    return folder, result["bird.mesh"], np.asarray(result["indicator"])


def area_weighted_by_matrix(mesh: Mesh, values: np.ndarray) -> np.ndarray:
    """The area-weighted vertex average as (A W) v / (A w): another way to compute it."""
    m = mesh.n_faces
    incidence = sp.csr_matrix((np.ones(3 * m), (mesh.faces.ravel(), np.repeat(np.arange(m), 3))),
                              shape=(mesh.n_vertices, m))
    areas = face_areas(mesh.vertices, mesh.faces)
    return (incidence @ (areas * values)) / (incidence @ areas)


def test_open3d_reads_one_vertex_colour_per_vertex_matching_ours(indicator_ply):
    o3d = open3d_module()  # open3d as the project loads it (libusb first, where missing)
    folder, mesh, field = indicator_ply
    read = o3d.io.read_triangle_mesh(str(folder / "indicator.ply"))
    colours = np.asarray(read.vertex_colors)
    assert colours.shape == (mesh.n_vertices, 3)
    np.testing.assert_array_equal(np.asarray(read.vertices), mesh.vertices.astype(np.float32))
    expected = blue_to_red(area_weighted_by_matrix(mesh, field))
    assert np.abs(colours - expected).max() <= 1 / 255 + 1e-9
    assert np.ptp(colours, axis=0).max() > 0.5  # a real heat map, not one flat colour


def test_plyfile_sees_face_colours_and_vertex_colours(indicator_ply):
    plyfile = pytest.importorskip("plyfile")
    folder, mesh, field = indicator_ply
    ply = plyfile.PlyData.read(str(folder / "indicator.ply"))
    faces = ply["face"]
    np.testing.assert_array_equal(np.stack(faces["vertex_indices"]), mesh.faces)
    face_rgb = np.stack([faces["red"], faces["green"], faces["blue"]], axis=1)
    np.testing.assert_array_equal(face_rgb, np.round(blue_to_red(field) * 255))
    vertex_rgb = np.stack([ply["vertex"][c] for c in ("red", "green", "blue")], axis=1)
    assert vertex_rgb.dtype == np.uint8 and len(vertex_rgb) == mesh.n_vertices
    # Our own reader still reads the geometry of the coloured file exactly.
    np.testing.assert_array_equal(read_mesh(folder / "indicator.ply").faces, mesh.faces)


def test_vertex_average_weights_faces_by_area():
    # Two triangles sharing the edge (1, 2): areas 0.5 and 1.5, values 0 and 1.
    vertices = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [2, 2, 0.0]])
    faces = np.array([[0, 1, 2], [1, 3, 2]])
    np.testing.assert_allclose(face_areas(vertices, faces), [0.5, 1.5])
    average = vertex_average(vertices, faces, np.array([0.0, 1.0]))
    np.testing.assert_allclose(average, [0.0, 0.75, 0.75, 1.0])
    rgb = vertex_average(vertices, faces, np.array([[1.0, 0, 0], [0, 0, 1.0]]))
    np.testing.assert_allclose(rgb[1], [0.25, 0, 0.75])


def test_vertex_colours_need_a_ply_and_the_right_shape(tmp_path):
    mesh = Mesh(np.eye(3), [[0, 1, 2]])
    with pytest.raises(InvalidInput, match="need a .ply"):
        write_mesh(tmp_path / "m.obj", mesh, vertex_colors=np.zeros((3, 3)))
    with pytest.raises(InvalidInput, match=r"vertex_colors have shape \(2, 3\), expected \(3, 3\)"):
        write_mesh(tmp_path / "m.ply", mesh, vertex_colors=np.zeros((2, 3)))
    assert not list(tmp_path.iterdir())


def test_save_mesh_obj_keeps_the_reference_exactly_at_float32(indicator_ply):
    """The demo's reference OBJ beside its point caches: same vertex order, count and faces."""
    folder, mesh, _ = indicator_ply
    back = read_mesh(folder / "bird-reference.obj")
    np.testing.assert_array_equal(back.faces, mesh.faces)
    np.testing.assert_array_equal(back.vertices.astype(np.float32), mesh.vertices.astype(np.float32))
