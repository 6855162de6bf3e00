"""Meshes and files no one should have to clean by hand: each gives a result without NaN,
or a clear error naming what is wrong; never a crash."""

from __future__ import annotations

import numpy as np
import pytest
from pipelines import plain_transfer
from synthetic import bending_tube

from animsynth.graph import Graph
from animsynth.nodes.formats import write_mesh
from animsynth.nodes.kernels.mesh import Animation, Mesh, bounding_box_diagonal
from animsynth.runtime import Session


@pytest.fixture(scope="module")
def tube():
    return bending_tube(n_frames=3, n_along=20, n_around=12)


def pairs_of(mesh: Mesh, step: int = 23) -> list[list[int]]:
    return [[i, i] for i in range(0, mesh.n_vertices, step)]


def assert_sane(result, target: Mesh) -> None:
    assert result.ok, [str(f) for f in result.failures]
    frames = result["result"].frames
    assert np.isfinite(frames).all()
    # Bending half a tube keeps every vertex within the tube's reach.
    assert np.abs(frames).max() < 2 * bounding_box_diagonal(target.vertices)


def test_degenerate_target_faces_give_a_finite_result(tmp_path, tube):
    mesh = tube.animation.reference
    faces = np.concatenate([mesh.faces, [[0, 0, 1], [2, 3, 3]]])  # two zero-area faces
    target = Mesh(mesh.vertices, faces)
    assert_sane(plain_transfer(tmp_path, tube.animation, target, pairs_of(mesh)).run(), target)


def test_unreferenced_target_vertices_stay_put(tmp_path, tube):
    mesh = tube.animation.reference
    loose = np.array([[9.0, 9.0, 9.0], [-9.0, 9.0, 9.0]])
    target = Mesh(np.concatenate([mesh.vertices, loose]), mesh.faces)
    result = plain_transfer(tmp_path, tube.animation, target, pairs_of(mesh)).run()
    assert_sane(result, target)
    np.testing.assert_allclose(result["result"].frames[:, -2:], np.broadcast_to(loose, (3, 2, 3)),
                               atol=1e-6)


def test_non_manifold_target_edge_gives_a_finite_result(tmp_path, tube):
    mesh = tube.animation.reference
    a, b = mesh.faces[0, :2]
    fin = mesh.vertices[[a, b]].mean(axis=0) + [0.0, 0.0, 0.3]
    target = Mesh(np.concatenate([mesh.vertices, [fin]]),
                  np.concatenate([mesh.faces, [[b, a, mesh.n_vertices]]]))  # a third face on a-b
    assert_sane(plain_transfer(tmp_path, tube.animation, target, pairs_of(mesh)).run(), target)


def test_marker_out_of_range_is_named(tmp_path, tube):
    mesh = tube.animation.reference
    session = plain_transfer(tmp_path, tube.animation, mesh, [[0, 0], [5, mesh.n_vertices + 3]])
    result = session.run()
    failure = result.failures[0]
    assert failure.node_id == "markers" and failure.bad_input
    assert f"target vertex {mesh.n_vertices + 3} is out of range" in str(failure)
    assert result.statuses["result"] == "blocked"
    assert result.statuses["grads"] == "computed"  # the independent branch ran


def test_nan_vertices_are_rejected_naming_the_file(tmp_path, tube):
    (tmp_path / "nan.obj").write_text("v 0 0 0\nv 1 0 nan\nv 0 1 0\nf 1 2 3\n")
    g = Graph(tmp_path)
    g.add("mesh", "load_mesh", path="nan.obj")
    failure = Session(g, cache_dir=False).run().failures[0]
    assert failure.bad_input and "nan.obj" in str(failure) and "line 2" in str(failure)


def test_nan_in_a_mesh_built_in_python_is_rejected_by_the_kernels(tube):
    from animsynth.nodes.kernels.errors import InvalidInput
    from animsynth.nodes.kernels.warp import warp_meshes

    mesh = tube.animation.reference
    vertices = mesh.vertices.copy()
    vertices[7, 1] = np.inf
    with pytest.raises(InvalidInput, match="1 vertices have NaN or Inf coordinates"):
        warp_meshes(vertices, mesh.faces, mesh.vertices, mesh.faces, np.array([[0, 0]]))


def test_frames_with_another_connectivity_are_rejected(tmp_path, tube):
    mesh = tube.animation.reference
    frames = tmp_path / "frames"
    frames.mkdir()
    write_mesh(frames / "frame_reference.obj", mesh)
    write_mesh(frames / "frame_0000.obj", mesh)
    write_mesh(frames / "frame_0001.obj", Mesh(mesh.vertices, mesh.faces[::-1]))
    g = Graph(tmp_path)
    g.add("anim", "load_animation", path="frames")
    failure = Session(g, cache_dir=False).run().failures[0]
    assert failure.bad_input and "frame_0001.obj" in str(failure)


def test_an_animation_of_another_vertex_count_is_rejected():
    from animsynth.nodes.kernels.errors import InvalidInput

    mesh = bending_tube(n_frames=1, n_along=8, n_around=6).animation.reference
    with pytest.raises(InvalidInput, match=r"expected \(k, \d+, 3\) to match the reference"):
        Animation(mesh, np.zeros((2, mesh.n_vertices - 1, 3)))


def test_a_target_part_without_markers_is_named(tmp_path, tube):
    mesh = tube.animation.reference
    far = Mesh(mesh.vertices + [10.0, 0.0, 0.0], mesh.faces)
    target = Mesh(np.concatenate([mesh.vertices, far.vertices]),
                  np.concatenate([mesh.faces, far.faces + mesh.n_vertices]))
    result = plain_transfer(tmp_path, tube.animation, target, pairs_of(mesh)).run()
    failure = result.failures[0]
    assert failure.node_id == "warp" and failure.bad_input
    assert "has no marker" in str(failure)


def test_work_too_big_for_memory_is_refused_before_it_starts(tmp_path, tube, monkeypatch):
    import animsynth.nodes.kernels.resources as resources

    monkeypatch.setattr(resources, "available_memory", lambda: 1 << 10)  # 1 kB left
    mesh = tube.animation.reference
    result = plain_transfer(tmp_path, tube.animation, mesh, pairs_of(mesh)).run()
    failure = {f.node_id: f for f in result.failures}["grads"]
    assert failure.bad_input
    assert "gradients of 3 frames x" in str(failure) and "GB is available" in str(failure)
    assert result.statuses["result"] == "blocked"


def test_near_degenerate_target_faces_give_a_finite_result(tmp_path, tube):
    mesh = tube.animation.reference
    vertices = mesh.vertices.copy()
    a, b, c = mesh.faces[10]
    vertices[c] = vertices[a] + (vertices[b] - vertices[a]) * 0.5 + 1e-9  # a sliver
    target = Mesh(vertices, mesh.faces)
    assert_sane(plain_transfer(tmp_path, tube.animation, target, pairs_of(mesh)).run(), target)


def test_nearly_coincident_markers_give_a_finite_result(tmp_path, tube):
    mesh = tube.animation.reference
    a, b = mesh.faces[0, :2]  # neighbours, sent to the same target vertex
    pairs = [*pairs_of(mesh), [int(a), int(a)], [int(b), int(a)]]
    assert_sane(plain_transfer(tmp_path, tube.animation, mesh, pairs).run(), mesh)


def test_markers_all_on_one_side_still_give_a_finite_result(tmp_path, tube):
    mesh = tube.animation.reference
    left = np.flatnonzero(mesh.vertices[:, 0] < -1.5)[::5]
    pairs = [[int(i), int(i)] for i in left]
    assert_sane(plain_transfer(tmp_path, tube.animation, mesh, pairs).run(), mesh)


def test_every_component_of_a_target_is_anchored(tmp_path, tube):
    source = tube.animation.reference
    twin = Mesh(np.concatenate([source.vertices, source.vertices + [0.0, 3.0, 0.0]]),
                np.concatenate([source.faces, source.faces + source.n_vertices]))
    two = Animation(twin, np.concatenate([tube.animation.frames,
                                          tube.animation.frames + [0.0, 3.0, 0.0]], axis=1))
    pairs = pairs_of(twin)
    result = plain_transfer(tmp_path, two, twin, pairs).run()
    assert_sane(result, twin)
    anchors = result["solver"].anchors
    assert len(anchors) == 2
    assert (anchors < source.n_vertices).sum() == 1  # one in each tube
