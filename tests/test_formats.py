"""Readers and writers of animsynth.nodes.formats on small files built by hand."""

from __future__ import annotations

import os
import struct
import tracemalloc
import zipfile
from pathlib import Path

import numpy as np
import pytest

from animsynth.nodes.formats import (
    dispatch,
    read_animation,
    read_markers,
    read_mesh,
    write_animation,
    write_mesh,
)
from animsynth.nodes.formats.atomic import atomic_write
from animsynth.nodes.kernels.errors import InvalidInput
from animsynth.nodes.kernels.mesh import Animation, Mesh

FLOAT32 = {"atol": 1e-6, "rtol": 1e-6}


def cube() -> Mesh:
    """Unit cube, 8 vertices, 12 outward triangles."""
    vertices = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], float)
    faces = np.array([[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
                      [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]])
    return Mesh(vertices, faces)


def wobble(k: int = 4, fps: float = 30.0) -> Animation:
    """The cube squashed and moved differently in each of k frames."""
    mesh = cube()
    t = np.arange(k)[:, None, None]
    frames = mesh.vertices * (1 + 0.1 * np.sin(t + mesh.vertices)) + 0.25 * t
    return Animation(mesh, frames, fps)


def write_text(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


def assert_error(match: str, reader, *args, **kwargs) -> InvalidInput:
    with pytest.raises(InvalidInput, match=match) as info:
        reader(*args, **kwargs)
    return info.value


# --- round trips through every writer -------------------------------------------------------

ANIMATION_TARGETS = ["a.npz", "a.pc2", "a.mdd", "a.glb", "seq/frame_####.obj", "folder/",
                     "plyseq/f_##.ply"]


@pytest.mark.parametrize("name", ANIMATION_TARGETS)
def test_every_animation_writer_reads_back_the_same_frames_and_faces(tmp_path, name):
    animation = wobble()
    path = os.fspath(tmp_path / name) + ("/" if name.endswith("/") else "")
    write_animation(path, animation)
    needs_reference = name.endswith((".pc2", ".mdd"))
    back = read_animation(path, reference=animation.reference if needs_reference else None,
                          fps=None if name.endswith((".npz", ".mdd", ".glb")) else 30.0)
    np.testing.assert_allclose(back.frames, animation.frames, **FLOAT32)
    np.testing.assert_allclose(back.reference.vertices, animation.reference.vertices, **FLOAT32)
    np.testing.assert_array_equal(back.reference.faces, animation.reference.faces)
    assert back.fps == 30.0


@pytest.mark.parametrize("suffix", [".obj", ".ply", ".npz"])
def test_every_mesh_writer_reads_back_the_same_vertices_and_faces(tmp_path, suffix):
    mesh = Mesh(cube().vertices * 1000.5 - 3.25, cube().faces)
    write_mesh(tmp_path / f"m{suffix}", mesh)
    back = read_mesh(tmp_path / f"m{suffix}")
    np.testing.assert_allclose(back.vertices, mesh.vertices, rtol=1e-7)
    np.testing.assert_array_equal(back.faces, mesh.faces)


def test_ply_face_colors_are_uchar_rgb_on_faces(tmp_path):
    mesh = cube()
    colors = np.linspace(0, 1, 36).reshape(12, 3)
    write_mesh(tmp_path / "c.ply", mesh, face_colors=colors)
    data = (tmp_path / "c.ply").read_bytes()
    header, body = data.split(b"end_header\n")
    assert b"element face 12\nproperty list uchar int vertex_indices\nproperty uchar red\n" \
           b"property uchar green\nproperty uchar blue\n" in header
    records = np.frombuffer(body[8 * 12:], dtype=[("n", "u1"), ("v", "<i4", 3), ("c", "u1", 3)])
    np.testing.assert_array_equal(records["n"], 3)
    np.testing.assert_array_equal(records["v"], mesh.faces)
    np.testing.assert_array_equal(records["c"], np.round(colors * 255))
    np.testing.assert_array_equal(read_mesh(tmp_path / "c.ply").faces, mesh.faces)


def test_face_colors_rejected_for_formats_without_them(tmp_path):
    assert_error("need a .ply", write_mesh, tmp_path / "c.obj", cube(), np.zeros((12, 3)))
    assert_error(r"shape \(2, 3\)", write_mesh, tmp_path / "c.ply", cube(), np.zeros((2, 3)))
    assert not list(tmp_path.iterdir())


def test_mdd_stores_big_endian_counts_and_frame_times(tmp_path):
    write_animation(tmp_path / "a.mdd", wobble(k=3, fps=25.0))
    data = (tmp_path / "a.mdd").read_bytes()
    assert struct.unpack_from(">ii", data) == (3, 8)
    np.testing.assert_allclose(np.frombuffer(data, ">f4", 3, 8), [0, 0.04, 0.08], rtol=1e-6)
    assert len(data) == 8 + 12 + 3 * 8 * 12


def test_pc2_header_fields(tmp_path):
    write_animation(tmp_path / "a.pc2", wobble(k=5))
    data = (tmp_path / "a.pc2").read_bytes()
    assert struct.unpack_from("<12siiffi", data) == (b"POINTCACHE2\0", 1, 8, 0.0, 1.0, 5)
    assert len(data) == 32 + 5 * 8 * 12


def test_mdd_with_blender_exporters_extra_rest_block_drops_it(tmp_path):
    animation = wobble(k=2)
    rest = animation.reference.vertices.astype(">f4").tobytes()
    times = np.array([0, 1 / 30], ">f4").tobytes()
    body = rest + animation.frames.astype(">f4").tobytes()
    (tmp_path / "b.mdd").write_bytes(struct.pack(">ii", 2, 8) + times + body)
    back = read_animation(tmp_path / "b.mdd", reference=animation.reference)
    np.testing.assert_allclose(back.frames, animation.frames, **FLOAT32)


# --- atomic writes ---------------------------------------------------------------------------

def test_atomic_write_leaves_nothing_when_the_block_fails(tmp_path):
    target = tmp_path / "out.bin"
    target.write_bytes(b"old")
    with pytest.raises(RuntimeError), atomic_write(target) as file:
        file.write(b"partial")
        raise RuntimeError("disk full")
    assert target.read_bytes() == b"old"
    assert [p.name for p in tmp_path.iterdir()] == ["out.bin"]


def test_writer_refuses_nan_frames_and_writes_nothing(tmp_path):
    animation = wobble()
    frames = animation.frames.copy()
    frames[2, 5, 1] = np.nan
    bad = Animation(animation.reference, frames)
    for name in ["a.npz", "a.pc2", "a.mdd", "a.glb", "s/f_#.obj"]:
        error = assert_error("frame 2, vertex 5", write_animation, tmp_path / name, bad)
        assert name.split("/")[0] in str(error)
    assert not [p for p in tmp_path.rglob("*") if p.is_file()]


def test_sequence_failing_midway_leaves_no_frame_files(tmp_path, monkeypatch):
    calls = []

    def failing_write_obj(path, mesh):
        calls.append(path)
        if len(calls) == 3:
            raise OSError("disk full")
        Path(path).write_text("partial")

    monkeypatch.setattr(dispatch, "write_obj", failing_write_obj)
    with pytest.raises(OSError):
        write_animation(tmp_path / "seq" / "f_####.obj", wobble())
    assert list((tmp_path / "seq").iterdir()) == []


def test_rewriting_a_shorter_sequence_removes_the_stale_frames(tmp_path):
    write_animation(tmp_path / "f_###.obj", wobble(k=5))
    (tmp_path / "notes.txt").write_text("keep me")
    write_animation(tmp_path / "f_###.obj", wobble(k=2))
    assert sorted(p.name for p in tmp_path.iterdir()) == \
        ["f_000.obj", "f_001.obj", "f_reference.obj", "notes.txt"]
    assert read_animation(tmp_path / "f_###.obj", fps=30).n_frames == 2


# --- OBJ -------------------------------------------------------------------------------------

OBJ_SQUARE_PLUS = """# a quad, a pentagon and a triangle
v 0 0 0
v 1 0 0
v 1 1 0
v 0 1 0
v 2 0.5 0
f 1 2 3 4
f 2 5 3 1 4
f 1 2 5
"""


def test_obj_polygons_are_fan_triangulated_in_order(tmp_path):
    mesh = read_mesh(write_text(tmp_path / "p.obj", OBJ_SQUARE_PLUS))
    assert mesh.faces.tolist() == [[0, 1, 2], [0, 2, 3],
                                   [1, 4, 2], [1, 2, 0], [1, 0, 3],
                                   [0, 1, 4]]


def test_obj_negative_indices_count_back_from_the_line(tmp_path):
    text = "v 0 0 0\nv 1 0 0\nv 0 1 0\nf -3 -2 -1\nv 0 0 1\nf -4 -1 -2\nf 1/1/1 -1//2 3/4\n"
    mesh = read_mesh(write_text(tmp_path / "n.obj", text))
    assert mesh.faces.tolist() == [[0, 1, 2], [0, 3, 2], [0, 3, 2]]


def test_obj_accepts_all_corner_forms_and_ignores_other_statements(tmp_path):
    text = ("mtllib x.mtl\r\no thing\r\nv 0 0 0 1.0\r\nv\t1 0 0 0.5 0.5 0.5\r\nv 0 1 0 # tip\r\n"
            "vt 0 0\r\nvn 0 0 1\r\ng part\r\nusemtl red\r\ns off\r\nl 1 2\r\n"
            "f 1/1/1 2/1/1 3/1/1\r\nf 1//1 2//1 3//1\r\nf 1/1 2/1 3/1 # comment 9 9\r\nf 1 2 3")
    mesh = read_mesh(write_text(tmp_path / "c.obj", text))
    np.testing.assert_array_equal(mesh.vertices, [[0, 0, 0], [1, 0, 0], [0, 1, 0]])
    assert mesh.faces.tolist() == [[0, 1, 2]] * 4


def test_obj_keeps_unreferenced_vertices_in_file_order(tmp_path):
    text = "v 9 9 9\nv 0 0 0\nv 1 0 0\nv 7 7 7\nv 0 1 0\nv 8 8 8\nf 2 3 5\n"
    mesh = read_mesh(write_text(tmp_path / "u.obj", text))
    assert mesh.n_vertices == 6
    np.testing.assert_array_equal(mesh.vertices[[0, 3, 5], 0], [9, 7, 8])
    assert mesh.faces.tolist() == [[1, 2, 4]]


@pytest.mark.parametrize("text, message", [
    ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\nv 0.5 0.", r"line 5: 'v' needs 3 coordinates, found 2"),
    ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2", r"line 4: face needs at least 3 corners, found 2"),
    ("v 0 0 0\nv 1 0 0\nv 0 1 0\n\nf 1 2 3\nf 1 2 4\n", r"line 6: vertex index 4 out of range"),
    ("v 0 0 0\nv 1 0 0\nf 1 2 -3\nv 0 1 0\n", r"line 3: relative vertex index -3 reaches before"),
    ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 0 1 2\n", r"line 4: vertex index 0 is invalid"),
    ("v 0 0 0\nv 1 0 zero\nv 0 1 0\nf 1 2 3\n", r"line 2: vertex coordinate 'zero' is not"),
    ("v 0 0 0\nv 1 nan 0\nv 0 1 0\nf 1 2 3\n", r"line 2: vertex has a NaN or Inf"),
    ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3.5\n", r"line 4: vertex index '3.5' is not"),
    ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 /3\n", r"line 4: face corner '/3' has no vertex index"),
    ("v 0 0 0\nv 1 0 0\n", r"has no faces"),
])
def test_obj_errors_name_file_and_line(tmp_path, text, message):
    path = write_text(tmp_path / "bad.obj", text)
    error = assert_error(message, read_mesh, path)
    assert str(path) in str(error)


# --- PLY -------------------------------------------------------------------------------------

def ply_binary(order: str, vertices, polygons) -> bytes:
    """A PLY with odd types and extra properties around the ones the reader needs."""
    header = (f"ply\nformat {'binary_little_endian' if order == '<' else 'binary_big_endian'} 1.0\n"
              "comment extra props everywhere\nelement vertex {n}\nproperty double x\n"
              "property uchar flag\nproperty float y\nproperty short z\nproperty list uchar int8 w\n"
              "element face {m}\nproperty float quality\nproperty list ushort uint vertex_indices\n"
              "property list uchar float texcoord\nelement edge 1\nproperty int a\nproperty int b\n"
              "end_header\n").format(n=len(vertices), m=len(polygons))
    body = b"".join(struct.pack(order + "dBfhBbb", x, 7, y, z, 2, -1, 1) for x, y, z in vertices)
    for polygon in polygons:
        body += struct.pack(f"{order}fH{len(polygon)}IB2f", 0.5, len(polygon), *polygon, 2, 0, 1)
    return header.encode() + body + struct.pack(order + "ii", 0, 1)


PLY_VERTICES = [(0.0, 0.0, 0), (1.5, 0.0, 1), (1.0, 1.0, 2), (0.0, 1.0, 3), (2.0, 0.5, 4)]
PLY_POLYGONS = [[0, 1, 2, 3], [1, 4, 2], [1, 4, 2, 3, 0]]
PLY_TRIANGLES = [[0, 1, 2], [0, 2, 3], [1, 4, 2], [1, 4, 2], [1, 2, 3], [1, 3, 0]]


@pytest.mark.parametrize("order", ["<", ">"])
def test_ply_binary_any_types_and_extra_properties(tmp_path, order):
    (tmp_path / "b.ply").write_bytes(ply_binary(order, PLY_VERTICES, PLY_POLYGONS))
    mesh = read_mesh(tmp_path / "b.ply")
    np.testing.assert_array_equal(mesh.vertices, PLY_VERTICES)
    assert mesh.faces.tolist() == PLY_TRIANGLES


def test_ply_binary_many_mixed_polygons(tmp_path):
    rng = np.random.default_rng(1)
    sizes = rng.integers(3, 7, 5000)
    polygons = [list(rng.integers(0, 5, s)) for s in sizes]
    (tmp_path / "m.ply").write_bytes(ply_binary("<", PLY_VERTICES, polygons))
    faces = read_mesh(tmp_path / "m.ply").faces
    expected = [[p[0], p[j], p[j + 1]] for p in polygons for j in range(1, len(p) - 1)]
    np.testing.assert_array_equal(faces, expected)


def test_ply_ascii_with_polygons_and_vertex_index_name(tmp_path):
    text = ("ply\nformat ascii 1.0\nelement vertex 5\nproperty float x\nproperty float y\n"
            "property float z\nproperty uchar red\nelement face 3\nproperty list uchar int "
            "vertex_index\nproperty int material\nend_header\n"
            + "".join(f"{x} {y} {z} 255\n" for x, y, z in PLY_VERTICES)
            + "".join(f"{len(p)} {' '.join(map(str, p))} 7\n" for p in PLY_POLYGONS))
    mesh = read_mesh(write_text(tmp_path / "a.ply", text))
    np.testing.assert_array_equal(mesh.vertices, PLY_VERTICES)
    assert mesh.faces.tolist() == PLY_TRIANGLES


def test_ply_ascii_mixed_polygons_with_float_face_property(tmp_path):
    text = ("ply\nformat ascii 1.0\nelement vertex 5\nproperty float x\nproperty float y\n"
            "property float z\nelement face 3\nproperty float quality\n"
            "property list uchar int vertex_indices\nend_header\n"
            + "".join(f"{x} {y} {z}\n" for x, y, z in PLY_VERTICES)
            + "".join(f"0.25 {len(p)} {' '.join(map(str, p))}\n" for p in PLY_POLYGONS))
    assert read_mesh(write_text(tmp_path / "q.ply", text)).faces.tolist() == PLY_TRIANGLES


def ply_ascii_triangle(vertex_count: int = 3, face_count: int = 1, body: str | None = None) -> str:
    return ("ply\nformat ascii 1.0\n"
            f"element vertex {vertex_count}\nproperty float x\nproperty float y\nproperty float z\n"
            f"element face {face_count}\nproperty list uchar int vertex_indices\nend_header\n"
            + (body if body is not None else "0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n"))


@pytest.mark.parametrize("text, message", [
    (ply_ascii_triangle(face_count=2), r"element 'face' row 1 \(end of file\) runs past the end"),
    (ply_ascii_triangle(vertex_count=2), r"6 values after the last element \(line 12\): the header"),
    (ply_ascii_triangle(face_count=0), r"4 values after the last element \(line 13\)"),
    (ply_ascii_triangle(body="0 0 0\n1 0 0\n0 1 0\n3 0 1 3\n"),
     r"element 'face' row 0 \(line 13\): vertex index 3 out of range for 3 vertices"),
    (ply_ascii_triangle(body="0 0 0\n1 0 x\n0 1 0\n3 0 1 2\n"), r"line 11: value 'x' is not"),
    (ply_ascii_triangle(body="0 0 0\n1 0 inf\n0 1 0\n3 0 1 2\n"), r"'vertex' row 1 \(line 11\): NaN or Inf"),
    (ply_ascii_triangle(body="0 0 0\n1 0 0\n0 1 0\n2 0 1\n"), r"row 0 .*needs at least 3 corners"),
    (ply_ascii_triangle(body="0 0 0\n1 0 0\n0 1 0\n3 0 1.5 2\n"),
     r"line 13: expected an integer, found 1.5"),
    (ply_ascii_triangle(body="0 0 0\n1 0 0\n0 1 0\n3.0001 0 1 2\n"),
     r"line 13: expected an integer, found 3.0001"),
    (ply_ascii_triangle().replace("float z", "flaot z"), r"header line 6 .*unknown property type"),
    (ply_ascii_triangle().replace("end_header", "end"), r"no 'end_header'"),
    ("plx\n", r"not a PLY file"),
])
def test_ply_errors_name_file_and_place(tmp_path, text, message):
    path = write_text(tmp_path / "bad.ply", text)
    error = assert_error(message, read_mesh, path)
    assert str(path) in str(error)


def test_ply_binary_truncated_body_names_element_and_row(tmp_path):
    data = ply_binary("<", PLY_VERTICES, PLY_POLYGONS)
    (tmp_path / "t.ply").write_bytes(data[:-20])
    assert_error(r"element 'face' row 2 \(body byte \d+\) runs past the end", read_mesh,
                 tmp_path / "t.ply")


def test_ply_absurd_count_rejected_before_allocating(tmp_path):
    data = ply_binary("<", PLY_VERTICES, PLY_POLYGONS).replace(b"vertex 5", b"vertex 1000000000000")
    (tmp_path / "huge.ply").write_bytes(data)
    tracemalloc.start()
    assert_error(r"header field 'element vertex 1000000000000' \(header line 4\): needs at least",
                 read_mesh, tmp_path / "huge.ply")
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert peak < 10 << 20  # refused from the header, before any array of that count


# --- OFF -------------------------------------------------------------------------------------

def test_off_polygons_comments_and_colors(tmp_path):
    text = ("OFF\n# a comment\n5 3 0\n"
            + "".join(f"{x} {y} {z}\n" for x, y, z in PLY_VERTICES)
            + "".join(f"{len(p)} {' '.join(map(str, p))} 255 0 0\n" for p in PLY_POLYGONS))
    mesh = read_mesh(write_text(tmp_path / "m.off", text))
    np.testing.assert_array_equal(mesh.vertices, PLY_VERTICES)
    assert mesh.faces.tolist() == PLY_TRIANGLES


def test_off_counts_on_the_keyword_line(tmp_path):
    mesh = read_mesh(write_text(tmp_path / "m.off", "OFF 3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n"))
    assert mesh.faces.tolist() == [[0, 1, 2]]


@pytest.mark.parametrize("text, message", [
    ("OFF\n3 2 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n", r"line 2: header counts 3 vertices and 2 faces"),
    ("OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 5\n", r"line 6: vertex index 5 out of range"),
    ("OFF\n3 1 0\n0 0 0\n1 0\n0 1 0\n3 0 1 2\n", r"line 4: vertex needs 3 coordinates"),
    ("OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n4 0 1 2\n", r"line 6: face declares 4 corners"),
    ("PLY\n", r"line 1: not an ASCII OFF"),
])
def test_off_errors_name_file_and_line(tmp_path, text, message):
    path = write_text(tmp_path / "bad.off", text)
    assert str(path) in str(assert_error(message, read_mesh, path))


# --- NPZ -------------------------------------------------------------------------------------

def test_npz_animation_with_fps_and_mesh_from_it(tmp_path):
    animation = wobble()
    np.savez(tmp_path / "a.npz", reference=animation.reference.vertices.astype(np.float32),
             faces=animation.reference.faces.astype(np.int32),
             frames=animation.frames.astype(np.float32), fps=12.0)
    back = read_animation(tmp_path / "a.npz")
    assert back.fps == 12.0 and back.n_frames == 4
    assert read_animation(tmp_path / "a.npz", fps=50).fps == 50.0
    np.testing.assert_allclose(read_mesh(tmp_path / "a.npz").vertices, animation.reference.vertices)


@pytest.mark.parametrize("arrays, message", [
    ({"reference": np.zeros((8, 3)), "faces": cube().faces}, r"has no array 'frames' \(it has: "),
    ({"reference": np.zeros((8, 3)), "faces": cube().faces, "frames": np.zeros((2, 7, 3))},
     r"array 'frames': has shape \(2, 7, 3\), expected \(\*, 8, 3\)"),
    ({"reference": cube().vertices, "faces": cube().faces,
          "frames": np.where(np.arange(48).reshape(2, 8, 3) == 40, np.inf, 0.0)},
     r"array 'frames': frame 1, vertex 5 has a NaN or Inf"),
    ({"reference": cube().vertices, "faces": cube().faces.astype(float), "frames": np.zeros((1, 8, 3))},
     r"array 'faces': has dtype float64"),
    ({"reference": cube().vertices, "faces": np.array([object()] * 3), "frames": np.zeros((1, 8, 3))},
     r"array 'faces': has dtype object"),
])
def test_npz_errors_name_file_and_array(tmp_path, arrays, message):
    np.savez(tmp_path / "bad.npz", **arrays)
    error = assert_error(message, read_animation, tmp_path / "bad.npz")
    assert str(tmp_path / "bad.npz") in str(error)


def test_npz_header_claiming_absurd_shape_rejected_before_loading(tmp_path):
    np.savez(tmp_path / "ok.npz", reference=np.zeros((8, 3)), faces=cube().faces,
             frames=np.zeros((1, 8, 3)))
    with zipfile.ZipFile(tmp_path / "ok.npz") as source, \
            zipfile.ZipFile(tmp_path / "huge.npz", "w") as target:
        for name in source.namelist():
            data = source.read(name)
            if name == "frames.npy":
                data = data.replace(b"(1, 8, 3)", b"(10000000000000, 8, 3)")
            target.writestr(name, data)
    assert_error(r"array 'frames': header claims \d+ bytes", read_animation, tmp_path / "huge.npz")


def test_animation_npz_refuses_a_reference_it_would_ignore(tmp_path):
    write_animation(tmp_path / "a.npz", wobble())
    assert_error("holds its own reference", read_animation, tmp_path / "a.npz", reference=cube())


# --- point caches ----------------------------------------------------------------------------

def pc2_bytes(signature=b"POINTCACHE2\0", version=1, points=8, samples=2, extra=b"") -> bytes:
    header = struct.pack("<12siiffi", signature, version, points, 0.0, 1.0, samples)
    return header + np.zeros((2, 8, 3), "<f4").tobytes() + extra


@pytest.mark.parametrize("data, message", [
    (pc2_bytes(signature=b"POINTCACHE3\0"), r"header field 'signature'"),
    (pc2_bytes(version=2), r"header field 'version' is 2"),
    (pc2_bytes(samples=3), r"'numSamples' = 3, 'numPoints' = 8 need 320 bytes, the file has 224"),
    (pc2_bytes(samples=2**31 - 1), r"'numSamples' = 2147483647"),
    (pc2_bytes(extra=b"x"), r"need 224 bytes, the file has 225"),
    (pc2_bytes(points=-1), r"counts must be >= 0"),
    (pc2_bytes()[:20], r"shorter than the 32-byte PC2 header"),
])
def test_pc2_errors_name_file_and_header_field(tmp_path, data, message):
    (tmp_path / "bad.pc2").write_bytes(data)
    error = assert_error(message, read_animation, tmp_path / "bad.pc2", reference=cube())
    assert str(tmp_path / "bad.pc2") in str(error)


def test_point_cache_with_another_vertex_count_than_the_reference(tmp_path):
    write_animation(tmp_path / "a.pc2", wobble())
    small = Mesh(np.eye(3), [[0, 1, 2]])
    assert_error(r"'numPoints' is 8, but the reference mesh has 3", read_animation,
                 tmp_path / "a.pc2", reference=small)
    assert_error(r"give the reference mesh", read_animation, tmp_path / "a.pc2")


def test_mdd_wrong_size_names_header_fields(tmp_path):
    write_animation(tmp_path / "a.mdd", wobble())
    data = (tmp_path / "a.mdd").read_bytes()
    (tmp_path / "t.mdd").write_bytes(data[:-4])
    assert_error(r"'frames' = 4, 'points' = 8 need", read_animation, tmp_path / "t.mdd",
                 reference=cube())


# --- markers ---------------------------------------------------------------------------------

def test_markers_with_comments(tmp_path):
    path = write_text(tmp_path / "m.txt", "# source target\n0 5\n  7 2 # tail\n\n3\t3\n")
    markers = read_markers(path, n_source=8, n_target=8)
    assert markers.dtype == np.int64
    assert markers.tolist() == [[0, 5], [7, 2], [3, 3]]


@pytest.mark.parametrize("text, kwargs, message", [
    ("0 5\n1 9\n", {"n_target": 8}, r"line 2: target vertex 9 out of range for 8 target"),
    ("0 5\n8 1\n", {"n_source": 8}, r"line 2: source vertex 8 out of range for 8 source"),
    ("0 5\n-1 1\n", {}, r"line 2: source vertex -1 out of range"),
    ("0 5\n1 2 3\n", {}, r"line 2: expected 'source_vertex target_vertex', found 3"),
    ("0 5\n1 x\n", {}, r"line 2: vertex index 'x' is not a valid number"),
    ("# nothing\n", {}, r"no marker pairs"),
])
def test_marker_errors_name_file_and_line(tmp_path, text, kwargs, message):
    path = write_text(tmp_path / "m.txt", text)
    assert str(path) in str(assert_error(message, read_markers, path, **kwargs))


# --- frame sequences -------------------------------------------------------------------------

def test_sequence_sorted_naturally_and_reference_file_not_a_frame(tmp_path):
    animation = wobble(k=3)
    for number, positions in zip([2, 10, 1], animation.frames[[1, 2, 0]]):
        write_mesh(tmp_path / f"walk{number}.obj", Mesh(positions, cube().faces))
    write_mesh(tmp_path / "walk-reference.obj", cube())
    for path in [tmp_path, tmp_path / "walk*.obj"]:
        back = read_animation(path)
        np.testing.assert_allclose(back.frames, animation.frames, **FLOAT32)
        np.testing.assert_allclose(back.reference.vertices, cube().vertices)
    other = Mesh(cube().vertices + 5, cube().faces)
    explicit = read_animation(tmp_path / "walk*.obj", reference=other)
    # A file named as the reference is the rest pose, never a frame, even beside another one.
    assert explicit.n_frames == 3
    np.testing.assert_allclose(explicit.reference.vertices, other.vertices)


def test_sequence_frames_must_share_the_reference_connectivity(tmp_path):
    write_mesh(tmp_path / "f_reference.obj", cube())
    write_mesh(tmp_path / "f_0.obj", cube())
    write_mesh(tmp_path / "f_1.obj", Mesh(np.eye(3), [[0, 1, 2]]))
    assert_error(r"f_1.obj: frame has 3 vertices, the reference has 8", read_animation,
                 tmp_path / "f_#.obj")
    write_mesh(tmp_path / "f_1.obj", Mesh(cube().vertices, cube().faces[::-1]))
    assert_error(r"f_1.obj: frame's faces differ", read_animation, tmp_path / "f_#.obj")


def test_sequence_path_errors(tmp_path):
    assert_error("no frame files", read_animation, tmp_path / "none_#.obj")
    assert_error("exactly one run of '#'", write_animation, tmp_path / "a_#_#.obj", wobble())
    assert_error("not '.stl'", write_animation, tmp_path / "a_#.stl", wobble())


# --- dispatch and robustness -----------------------------------------------------------------

def test_unknown_extensions_list_the_known_ones(tmp_path):
    assert_error(r"cannot read meshes from '.stl' files "
                 r"\(known: .obj, .ply, .off, .npz, .usd, .usda, .usdc\)", read_mesh, tmp_path / "m.stl")
    assert_error(r"cannot write animations as '.fbx'", write_animation, tmp_path / "a.fbx",
                 wobble())
    assert_error(r"no such file", read_mesh, tmp_path / "missing.obj")


@pytest.mark.parametrize("suffix", [".obj", ".ply", ".off", ".npz", ".pc2", ".mdd", ".glb"])
def test_garbage_and_truncated_files_give_invalid_input(tmp_path, suffix):
    """Random bytes and every prefix-length cut of a valid file: a Mesh/Animation or InvalidInput."""
    animation = wobble()
    valid = tmp_path / f"valid{suffix}"
    if suffix in (".obj", ".ply", ".npz"):
        write_mesh(valid, animation.reference)
    elif suffix == ".off":
        write_text(valid, "OFF\n8 12 0\n" + "".join(f"{x} {y} {z}\n" for x, y, z in cube().vertices)
                   + "".join(f"3 {a} {b} {c}\n" for a, b, c in cube().faces))
    else:
        write_animation(valid, animation)
    data = valid.read_bytes()
    rng = np.random.default_rng(0)
    samples = [data[:cut] for cut in np.linspace(0, len(data) - 1, 25).astype(int)]
    samples += [rng.bytes(int(size)) for size in (1, 17, 100, 5000)]
    samples += [data[:40] + rng.bytes(200), bytes(rng.integers(32, 127, 3000, dtype=np.uint8))]
    read = read_mesh if suffix in (".obj", ".ply", ".off") else read_animation
    for i, sample in enumerate(samples):
        path = tmp_path / f"sample{i}{suffix}"
        path.write_bytes(sample)
        kwargs = {"reference": cube()} if suffix in (".pc2", ".mdd") else {}
        try:
            read(path, **kwargs)
        except InvalidInput as error:
            assert str(path) in str(error)
