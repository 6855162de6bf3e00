"""The load/save nodes in graphs: reading, inline markers, atomic outputs, file-change keys."""

from __future__ import annotations

import numpy as np
import pytest

import animsynth.nodes.steps  # noqa: F401  (registers the node types)
from animsynth.graph import Graph, GraphError
from animsynth.nodes.formats import read_animation, write_animation, write_mesh
from animsynth.nodes.kernels.errors import InvalidInput
from animsynth.nodes.kernels.mesh import Animation, Mesh
from animsynth.runtime import Session

TETRA = Mesh(np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1.0]]),
             np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]]))


def wobble() -> Animation:
    frames = TETRA.vertices[None] * np.linspace(1, 2, 5)[:, None, None]
    return Animation(TETRA, frames, fps=12)


def test_load_animation_gives_animation_and_reference_mesh_and_save_round_trips(tmp_path):
    write_animation(tmp_path / "in.npz", wobble())
    g = Graph(tmp_path)
    anim = g.add("anim", "load_animation", path="in.npz")
    g.add("save", "save_animation", animation=anim, path="out.glb")
    result = Session(g, cache_dir=False).run()
    assert result.ok
    np.testing.assert_array_equal(result["anim.mesh"].faces, TETRA.faces)
    again = read_animation(tmp_path / "out.glb")
    np.testing.assert_allclose(again.frames, wobble().frames, atol=1e-6)
    assert result["save"] == str(tmp_path / "out.glb")


def test_inline_markers_are_checked_against_the_meshes(tmp_path):
    write_mesh(tmp_path / "t.obj", TETRA)
    g = Graph(tmp_path)
    mesh = g.add("mesh", "load_mesh", path="t.obj")
    g.add("good", "load_markers", source=mesh, target=mesh, pairs=[[0, 0], [3, 2]])
    g.add("bad", "load_markers", source=mesh, target=mesh, pairs=[[0, 0], [1, 9]])
    result = Session(g, cache_dir=False).run()
    np.testing.assert_array_equal(result["good"], [[0, 0], [3, 2]])
    assert result.statuses["bad"] == "failed" and result.failures[0].bad_input
    messages = {f.node_id: str(f) for f in result.failures}
    assert "pairs[1]: target vertex 9 is out of range for 4 vertices" in messages["bad"]
    # What needs no mesh to be found wrong is refused when the node is added, before any run.
    for params, message in (({}, "set exactly one of 'path'"),
                            ({"pairs": [[1.5, 4]]}, r"item 0\[0\]: expected an integer"),
                            ({"pairs": [[True, 4]]}, r"item 0\[0\]: expected an integer"),
                            ({"pairs": [[0, 1, 2]]}, "expected a list of 2 values"),
                            ({"pairs": [[0, -1]]}, "non-negative integers"),
                            ({"pairs": []}, "pairs is empty")):
        with pytest.raises(GraphError, match=message):
            g.add("wrong", "load_markers", **params)


def test_output_files_of_unknown_kinds_are_refused_before_any_run(tmp_path):
    write_mesh(tmp_path / "t.obj", TETRA)
    g = Graph(tmp_path)
    mesh = g.add("mesh", "load_mesh", path="t.obj")
    with pytest.raises(GraphError, match="cannot write meshes as '.off'"):
        g.add("save", "save_mesh", mesh=mesh, path="out/t.off")
    g.add("save", "save_mesh", mesh=mesh, path="out/t.ply")
    with pytest.raises(GraphError, match="render_pair writes .png files, not '.jpg'"):
        g.add("picture", "render_pair", left=mesh, right=mesh, path="out/pair.jpg")


def test_bad_mesh_file_fails_the_loader_with_the_file_and_line(tmp_path):
    (tmp_path / "bad.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 7\n")
    g = Graph(tmp_path)
    g.add("mesh", "load_mesh", path="bad.obj")
    failure = Session(g, cache_dir=False).run().failures[0]
    assert failure.bad_input and "bad.obj" in str(failure) and "line 4" in str(failure)


def test_missing_input_file_is_a_validation_error(tmp_path):
    (tmp_path / "eagle.txt").write_text("0 0\n")
    g = Graph(tmp_path)
    with pytest.raises(GraphError, match=r"no such file 'eagel.txt' \(did you mean 'eagle.txt'\?\)"):
        g.add("m", "load_markers", path="eagel.txt")


def test_transform_scales_rotates_moves_and_keeps_mirrored_faces_outward(tmp_path):
    from animsynth.nodes.kernels.mesh import face_normals

    write_mesh(tmp_path / "t.obj", TETRA)
    g = Graph(tmp_path)
    mesh = g.add("mesh", "load_mesh", path="t.obj")
    g.add("turned", "transform", mesh=mesh, scale=[2, 2, 2], axis=[0, 0, 1], angle=90.0,
          translate=[1, 0, 0])
    g.add("mirrored", "transform", mesh=mesh, scale=[-1, 1, 1])
    result = Session(g, cache_dir=False).run()
    np.testing.assert_allclose(result["turned"].vertices[1], [1.0, 2.0, 0.0], atol=1e-12)
    mirrored = result["mirrored"]
    np.testing.assert_allclose(mirrored.vertices, TETRA.vertices * [-1, 1, 1])
    outward = face_normals(mirrored.vertices, mirrored.faces) * [-1, 1, 1]  # mirrored back
    np.testing.assert_allclose(outward, face_normals(TETRA.vertices, TETRA.faces), atol=1e-12)


def test_a_frame_pattern_is_a_valid_input_path(tmp_path):
    frames = np.stack([TETRA.vertices + i for i in range(3)])
    write_animation(tmp_path / "seq" / "frame_####.obj", Animation(TETRA, frames))
    g = Graph(tmp_path)
    g.add("walk", "load_animation", path="seq/frame_####.obj")
    assert Session(g, cache_dir=False).run()["walk"].n_frames == 3
    with pytest.raises(GraphError, match="no file matches"):
        g.add("none", "load_animation", path="seq/other_####.obj")


def test_weights_and_a_partition_become_face_fields_to_picture(tmp_path):
    from animsynth.nodes.kernels.partition import Partition
    from animsynth.nodes.steps.fields import FaceFieldOf

    write_mesh(tmp_path / "t.obj", TETRA)
    g = Graph(tmp_path)
    mesh = g.add("mesh", "load_mesh", path="t.obj")
    scribble = g.add("scribble", "scribble", mesh=mesh, faces=[0])
    weights = g.add("weights", "geodesic_weights", mesh=mesh, scribble=scribble, distance=2.0)
    field = g.add("field", "face_field", weights=weights)
    g.add("picture", "render_field", mesh=mesh, field=field, path="out/weights.png")
    result = Session(g, cache_dir=False).run()
    assert result.ok
    np.testing.assert_array_equal(result["field"], result["weights"])
    assert (tmp_path / "out" / "weights.png").is_file()
    flexibility = np.array([0.1, 0.9, 0.4, 0.0])
    partition = Partition(np.array([0, -1, 1, 0]), flexibility)
    node = FaceFieldOf()
    np.testing.assert_array_equal(node.compute(None, None, partition), flexibility)
    with pytest.raises(InvalidInput, match="exactly one"):
        node.compute(None, None, None)
