"""Hostile input files for the readers: valid samples, seeded corruptions, a timed harness.

A *format class* (``obj``, ``ply-binary``, ``glb`` ...) is a way of reading a file
(:class:`FormatClass`: a suffix, a reader and a check of what the reader
returned) plus a few valid sample files. :func:`cases` derives hostile files from
the samples with seeded mutations (truncations, bit flips, inserted huge numbers,
huge counts, NaN/Inf, negative and huge indices, duplicated or deleted lines,
empty files, random bytes, and format-aware ones for NPZ and glTF), so a failing
case is reproduced by its class, sample and seed. :func:`run_case` reads one case
in-process under a wall-clock limit (``signal.setitimer``) and classifies it:

- ``valid``: the reader returned a usable mesh, animation or marker array
  (finite values, indices in range);
- ``rejected``: it raised :class:`~animsynth.nodes.kernels.errors.InvalidInput` naming
  the file;
- ``traceback``: any other exception, or an InvalidInput that does not name the
  file, or a returned value that is not usable;
- ``hang``: it ran past the limit.
"""

from __future__ import annotations

import io
import json
import re
import signal
import struct
import time
import zipfile
from collections import Counter
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from animsynth.nodes.formats import read_animation, read_markers, read_mesh, write_animation, write_mesh
from animsynth.nodes.formats.sequence import write_sequence
from animsynth.nodes.kernels.errors import InvalidInput
from animsynth.nodes.kernels.mesh import Animation, Mesh

# Summary lines of the hostile suites, printed by conftest at the end of the run (a test
# cannot print past pytest's output capture).
SUMMARY_LINES: list[str] = []

# -- samples -----------------------------------------------------------------------------------

CUBE_VERTICES = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0],
                          [0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1]], dtype=np.float64)
CUBE_QUADS = np.array([[0, 3, 2, 1], [4, 5, 6, 7], [0, 1, 5, 4],
                       [2, 3, 7, 6], [1, 2, 6, 5], [0, 4, 7, 3]])
CUBE = Mesh(CUBE_VERTICES * 0.5 + 0.25,
            np.concatenate([CUBE_QUADS[:, [0, 1, 2]], CUBE_QUADS[:, [0, 2, 3]]]))


def cube_animation(k: int = 4) -> Animation:
    """The cube squashed a little more in every frame: (k, 8, 3) frames at 12 fps."""
    squash = 1.0 - 0.1 * np.arange(k)[:, None, None] * np.array([0.0, 0.0, 1.0])
    return Animation(CUBE, CUBE.vertices * squash + 0.01 * np.arange(k)[:, None, None], fps=12.0)


def _quad_lines(prefix: str, base: int) -> str:
    return "".join(f"{prefix}{' '.join(str(i + base) for i in quad)}\n" for quad in CUBE_QUADS)


def _vertex_lines(prefix: str = "") -> str:
    return "".join(f"{prefix}{x:.6g} {y:.6g} {z:.6g}\n" for x, y, z in CUBE.vertices)


OBJ_POLYGONS = (
    "# a cube of quads\no cube\n" + _vertex_lines("v ") + "vn 0 0 1\nvt 0.5 0.5\ng side\n"
    "f 1 4 3 2\nf 5//1 6//1 7//1 8//1\nf 1/1 2/1 6/1 5/1\nusemtl red\n"
    "f -6 -5 -1 -2   # 3 4 8 7, relative\nf 2/1/1 3/1/1 7/1/1 6/1/1\nf 1 5 8 4\n"
).encode()

OFF_POLYGONS = ("OFF\n# a cube\n8 6 12\n" + _vertex_lines() + _quad_lines("4 ", 0)).encode()

PLY_ASCII_POLYGONS = (
    "ply\nformat ascii 1.0\ncomment a cube of quads\nelement vertex 8\n"
    "property float x\nproperty float y\nproperty float z\nproperty uchar red\n"
    "element face 6\nproperty list uchar int vertex_indices\nelement edge 1\n"
    "property int vertex1\nproperty int vertex2\nend_header\n"
    + "".join(f"{x:.6g} {y:.6g} {z:.6g} 200\n" for x, y, z in CUBE.vertices)
    + "3 0 3 2\n5 0 3 2 1 0\n4 4 5 6 7\n4 0 1 5 4\n4 2 3 7 6\n4 1 2 6 5\n0 1\n"
).encode()


def ply_binary_polygons(order: str) -> bytes:
    """The cube as binary PLY with mixed triangles and quads, in byte order '<' or '>'."""
    name = {"<": "binary_little_endian", ">": "binary_big_endian"}[order]
    header = (f"ply\nformat {name} 1.0\nelement vertex 8\nproperty double x\nproperty float y\n"
              "property float z\nproperty short flags\nelement face 7\n"
              "property list uchar uint vertex_indices\nproperty uchar quality\nend_header\n")
    vertices = np.zeros(8, dtype=[("x", order + "f8"), ("y", order + "f4"), ("z", order + "f4"),
                                  ("flags", order + "i2")])
    vertices["x"], vertices["y"], vertices["z"] = CUBE.vertices.T
    rows = [bytes([3]) + np.array([0, 3, 2], dtype=order + "u4").tobytes() + b"\x07"]
    rows += [bytes([4]) + np.array(q, dtype=order + "u4").tobytes() + b"\x07" for q in CUBE_QUADS]
    return header.encode() + vertices.tobytes() + b"".join(rows)


MARKERS = b"# source target\n0 1\n2 3 # a pair\n\n5 7\n  6\t4\n"


@dataclass(frozen=True)
class FormatClass:
    """One way of reading a file, with the checks its result must pass.

    Attributes
    ----------
    name : str, for the counts
    suffix : str, the file extension the reader dispatches on
    read : callable(path) -> result
    check : callable(result) -> str or None, why the result is not usable
    """

    name: str
    suffix: str
    read: Callable[[Path], object]
    check: Callable[[object], str | None]


def mesh_problem(mesh: object) -> str | None:
    """Why a reader's result is not a usable mesh, or None."""
    if not isinstance(mesh, Mesh):
        return f"returned {type(mesh).__name__}, not a Mesh"
    v, f = mesh.vertices, mesh.faces
    if v.dtype != np.float64 or v.ndim != 2 or v.shape[1] != 3:
        return f"vertices {v.dtype} {v.shape}"
    if f.dtype != np.int64 or f.ndim != 2 or f.shape[1] != 3 or len(f) == 0:
        return f"faces {f.dtype} {f.shape}"
    if not np.isfinite(v).all():
        return "non-finite vertices"
    if f.min() < 0 or f.max() >= len(v):
        return f"face index out of range [{f.min()}, {f.max()}] for {len(v)} vertices"
    return None


def animation_problem(animation: object) -> str | None:
    """Why a reader's result is not a usable animation, or None."""
    if not isinstance(animation, Animation):
        return f"returned {type(animation).__name__}, not an Animation"
    problem = mesh_problem(animation.reference)
    if problem:
        return "reference: " + problem
    frames = animation.frames
    if frames.ndim != 3 or frames.shape[1:] != animation.reference.vertices.shape or len(frames) == 0:
        return f"frames {frames.shape}"
    if not np.isfinite(frames).all():
        return "non-finite frames"
    if not (np.isfinite(animation.fps) and animation.fps > 0):
        return f"fps {animation.fps}"
    return None


def markers_problem(pairs: object, n_source: int | None, n_target: int | None) -> str | None:
    """Why a marker reader's result is not usable, or None."""
    if not isinstance(pairs, np.ndarray) or pairs.dtype != np.int64 or pairs.ndim != 2:
        return f"returned {type(pairs).__name__}"
    if pairs.shape[1] != 2 or len(pairs) == 0 or pairs.min() < 0:
        return f"pairs {pairs.shape}, min {pairs.min() if pairs.size else None}"
    for column, limit in enumerate((n_source, n_target)):
        if limit is not None and pairs[:, column].max() >= limit:
            return f"column {column} reaches {pairs[:, column].max()} for {limit} vertices"
    return None


def format_classes(reference: Mesh, n_source: int, n_target: int) -> dict[str, FormatClass]:
    """The format classes, point caches read over ``reference``, markers checked against
    ``n_source`` and ``n_target`` vertices (and, as ``markers-unbounded``, against nothing)."""
    return {c.name: c for c in [
        FormatClass("obj", ".obj", read_mesh, mesh_problem),
        FormatClass("ply-ascii", ".ply", read_mesh, mesh_problem),
        FormatClass("ply-binary", ".ply", read_mesh, mesh_problem),
        FormatClass("off", ".off", read_mesh, mesh_problem),
        FormatClass("npz-mesh", ".npz", read_mesh, mesh_problem),
        FormatClass("npz-animation", ".npz", read_animation, animation_problem),
        FormatClass("pc2", ".pc2", lambda p: read_animation(p, reference=reference), animation_problem),
        FormatClass("mdd", ".mdd", lambda p: read_animation(p, reference=reference), animation_problem),
        FormatClass("glb", ".glb", read_animation, animation_problem),
        FormatClass("markers", ".txt", lambda p: read_markers(p, n_source, n_target),
                    lambda p: markers_problem(p, n_source, n_target)),
        FormatClass("markers-unbounded", ".txt", read_markers,
                    lambda p: markers_problem(p, None, None)),
        FormatClass("sequence", "/", read_animation, animation_problem),
    ]}


FORMAT_CLASSES = format_classes(CUBE, 8, 8)


def _written(write: Callable[[Path], None], name: str, folder: Path) -> bytes:
    path = folder / name
    write(path)
    return path.read_bytes()


def samples(folder: Path) -> dict[str, list[bytes]]:
    """Valid sample files per format class (sequences: a folder's frame files, see
    :func:`sequence_samples`), written into ``folder``."""
    animation = cube_animation()
    npz = io.BytesIO()
    np.savez_compressed(npz, reference=animation.reference.vertices.astype(np.float32),
                        faces=animation.reference.faces, frames=animation.frames, fps=np.float32(30))
    mesh_npz = io.BytesIO()
    np.savez_compressed(mesh_npz, vertices=CUBE.vertices, faces=CUBE.faces.astype(np.uint16))
    mdd = _written(lambda p: write_animation(p, animation), "a.mdd", folder)
    # Blender's Python exporter layout: one extra leading block, the rest pose.
    blender_mdd = mdd[:8 + 4 * animation.n_frames] + CUBE.vertices.astype(">f4").tobytes() \
        + mdd[8 + 4 * animation.n_frames:]
    glb_step = folder / "step.glb"
    from animsynth.nodes.formats.gltf import write_glb
    write_glb(glb_step, animation, interpolation="STEP")
    return {
        "obj": [OBJ_POLYGONS, _written(lambda p: write_mesh(p, CUBE), "m.obj", folder)],
        "ply-ascii": [PLY_ASCII_POLYGONS],
        "ply-binary": [ply_binary_polygons("<"), ply_binary_polygons(">"),
                       _written(lambda p: write_mesh(p, CUBE, face_colors=np.full((12, 3), 0.5)),
                                "m.ply", folder)],
        "off": [OFF_POLYGONS],
        "npz-mesh": [_written(lambda p: write_mesh(p, CUBE), "m.npz", folder), mesh_npz.getvalue()],
        "npz-animation": [_written(lambda p: write_animation(p, animation), "a.npz", folder),
                          npz.getvalue()],
        "pc2": [_written(lambda p: write_animation(p, animation), "a.pc2", folder)],
        "mdd": [mdd, blender_mdd],
        "glb": [_written(lambda p: write_animation(p, animation), "a.glb", folder),
                glb_step.read_bytes()],
        "markers": [MARKERS],
        "markers-unbounded": [MARKERS],
    }


def ply_ascii(mesh: Mesh) -> bytes:
    """A mesh as ASCII PLY, 6 significant digits."""
    header = (f"ply\nformat ascii 1.0\nelement vertex {mesh.n_vertices}\nproperty float x\n"
              f"property float y\nproperty float z\nelement face {mesh.n_faces}\n"
              "property list uchar int vertex_indices\nend_header\n")
    vertices = ("%.6g %.6g %.6g\n" * mesh.n_vertices) % tuple(mesh.vertices.ravel().tolist())
    faces = ("3 %d %d %d\n" * mesh.n_faces) % tuple(mesh.faces.ravel().tolist())
    return (header + vertices + faces).encode()


def off(mesh: Mesh) -> bytes:
    """A mesh as OFF, 6 significant digits."""
    vertices = ("%.6g %.6g %.6g\n" * mesh.n_vertices) % tuple(mesh.vertices.ravel().tolist())
    faces = ("3 %d %d %d\n" * mesh.n_faces) % tuple(mesh.faces.ravel().tolist())
    return f"OFF\n{mesh.n_vertices} {mesh.n_faces} 0\n{vertices}{faces}".encode()


def real_samples(data: Path, folder: Path) -> tuple[dict, list, Mesh]:
    """Samples derived from the real files in ``data`` (../shared/data).

    Returns
    -------
    samples : dict format class -> list of file contents, as :func:`samples`
    sequences : list of {name: content}, three horse poses and the reference
    reference : the gallop's rest pose, which the point caches move
    """
    horse_folder = data / "horse-camel" / "horse"
    horse = read_mesh(horse_folder / "horse-reference.obj")
    gallop = read_animation(data / "gallop" / "horse-gallop.npz")
    short = Animation(gallop.reference, gallop.frames[:12], gallop.fps)
    found = {
        "obj": [(horse_folder / "horse-reference.obj").read_bytes(),
                (data / "horse-camel" / "camel" / "camel-reference.obj").read_bytes()],
        "ply-ascii": [ply_ascii(horse)],
        "ply-binary": [_written(lambda p: write_mesh(p, horse), "h.ply", folder)],
        "off": [off(horse)],
        "npz-mesh": [(data / "gallop" / "horse-gallop.npz").read_bytes()],
        "npz-animation": [(data / "gallop" / "horse-gallop.npz").read_bytes()],
        "glb": [_written(lambda p: write_animation(p, short), "g.glb", folder)],
        "markers": [(data / "horse-camel" / "markers-horse-camel-107.txt").read_bytes(),
                    (data / "horse-camel" / "markers-horse-camel-17.txt").read_bytes()],
    }
    for suffix in ("pc2", "mdd"):
        found[suffix] = [_written(lambda p: write_animation(p, gallop), f"g.{suffix}", folder)]
    found["markers-unbounded"] = found["markers"]
    names = ["horse-reference.obj", "horse-01.obj", "horse-02.obj", "horse-03.obj"]
    sequences = [{name: (horse_folder / name).read_bytes() for name in names}]
    return found, sequences, gallop.reference


def sequence_samples(folder: Path) -> list[dict[str, bytes]]:
    """Valid frame sequences as {file name: content}: OBJ frames with a reference, PLY frames."""
    found = []
    for suffix in (".obj", ".ply"):
        out = folder / f"sequence{suffix[1:]}"
        write_sequence(out / f"frame_####{suffix}", cube_animation(3))
        found.append({p.name: p.read_bytes() for p in sorted(out.iterdir())})
    return found


# -- mutations ---------------------------------------------------------------------------------

HOSTILE_NUMBERS = [
    b"0", b"-1", b"-0", b"1.5", b"-7", b"99999999999999999999999", b"9" * 100_000, b"1" * 64,
    b"1e400", b"-1e400", b"1e-400", b"nan", b"NaN", b"inf", b"-inf", b"infinity",
    b"4294967295", b"4294967296", b"2147483647", b"2147483648", b"-2147483649",
    b"9223372036854775807", b"9223372036854775808", b"-9223372036854775809",
    b"18446744073709551616", b"1e18", b"1e19", b"0x10", b"1_0", b"+3", b"3.", b".", b"-", b"e5",
    b"\xff\xfe", b"1e9999999999", b"0" * 5000 + b"1", b"12345678901234567890123456789e-10",
]
HOSTILE_INTS = [0, 1, -1, 2, 3, 255, 256, 65535, 2**31 - 1, -2**31, 2**32 - 1, 10**9, 12, 8, 2**24]
_NUMBER = re.compile(rb"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?")
_FLOAT_SPECIALS = [np.nan, np.inf, -np.inf, 1e38, -1e38, 3e38, 1e-45, 0.0]


def _choice(rng: np.random.Generator, items: list):
    return items[int(rng.integers(len(items)))]


def truncate(blob: bytes, rng: np.random.Generator) -> bytes:
    return blob[: int(rng.integers(0, len(blob) + 1))]


def flip_bits(blob: bytes, rng: np.random.Generator) -> bytes:
    if not blob:
        return blob
    data = bytearray(blob)
    for _ in range(int(rng.integers(1, 9))):
        data[int(rng.integers(len(data)))] ^= 1 << int(rng.integers(8))
    return bytes(data)


def overwrite_bytes(blob: bytes, rng: np.random.Generator) -> bytes:
    if not blob:
        return blob
    data = bytearray(blob)
    for _ in range(int(rng.integers(1, 5))):
        data[int(rng.integers(len(data)))] = int(rng.integers(256))
    return bytes(data)


def _numbers(blob: bytes, header_only: bool) -> list[re.Match]:
    end = blob.find(b"end_header")
    region = blob[: end if end > 0 else min(len(blob), 64)] if header_only else blob
    return list(_NUMBER.finditer(region))


def replace_number(blob: bytes, rng: np.random.Generator, header_only: bool = False) -> bytes:
    """One number of a text file (of its header or first values) replaced by a hostile one."""
    found = _numbers(blob, header_only) or _numbers(blob, False)
    if not found:
        return blob + _choice(rng, HOSTILE_NUMBERS)
    match = _choice(rng, found)
    return blob[: match.start()] + _choice(rng, HOSTILE_NUMBERS) + blob[match.end() :]


def huge_count(blob: bytes, rng: np.random.Generator) -> bytes:
    return replace_number(blob, rng, header_only=True)


def insert_number(blob: bytes, rng: np.random.Generator) -> bytes:
    """A hostile number inserted at a random whitespace of a text file."""
    spaces = [m.start() for m in re.finditer(rb"[ \n]", blob)] or [len(blob)]
    at = _choice(rng, spaces)
    return blob[:at] + b" " + _choice(rng, HOSTILE_NUMBERS) + blob[at:]


def _lines(blob: bytes) -> list[bytes]:
    return blob.split(b"\n")


def duplicate_line(blob: bytes, rng: np.random.Generator) -> bytes:
    lines = _lines(blob)
    i = int(rng.integers(len(lines)))
    return b"\n".join(lines[: i + 1] + [lines[i]] * int(rng.integers(1, 4)) + lines[i + 1 :])


def delete_line(blob: bytes, rng: np.random.Generator) -> bytes:
    lines = _lines(blob)
    del lines[int(rng.integers(len(lines)))]
    return b"\n".join(lines)


def swap_lines(blob: bytes, rng: np.random.Generator) -> bytes:
    lines = _lines(blob)
    i, j = rng.integers(len(lines), size=2)
    lines[i], lines[j] = lines[j], lines[i]
    return b"\n".join(lines)


def huge_polygon(blob: bytes, rng: np.random.Generator) -> bytes:
    """A face line with very many corners (OBJ ``f``, OFF/PLY ``k i_1 ... i_k``)."""
    k = int(_choice(rng, [3, 100_000, 2**31, 10**12]))
    listed = min(k, 100_000) if rng.random() < 0.5 else 3
    corners = b" ".join(str(i % 8 + 1).encode() for i in range(listed))
    line = (b"f " if b"\nv " in blob else str(k).encode() + b" ") + corners
    lines = _lines(blob)
    lines.insert(int(rng.integers(len(lines) + 1)), line)
    return b"\n".join(lines)


def nan_token(blob: bytes, rng: np.random.Generator) -> bytes:
    found = _numbers(blob, False)
    if not found:
        return blob
    match = _choice(rng, found)
    return blob[: match.start()] + _choice(rng, [b"nan", b"inf", b"-inf", b"NAN", b"-nan"]) \
        + blob[match.end() :]


def empty(blob: bytes, rng: np.random.Generator) -> bytes:
    return _choice(rng, [b"", b"\n", b" ", b"\0" * 16, blob[:1]])


def random_bytes(blob: bytes, rng: np.random.Generator) -> bytes:
    size = int(rng.integers(0, 2 * len(blob) + 16))
    garbage = rng.integers(0, 256, size=size, dtype=np.uint8).tobytes()
    return garbage if rng.random() < 0.5 else blob[: int(rng.integers(len(blob) + 1))] + garbage


def binary_int(blob: bytes, rng: np.random.Generator) -> bytes:
    """A hostile 32-bit integer at a 4-aligned offset, often in the first 32 bytes (headers)."""
    if len(blob) < 4:
        return blob
    limit = min(len(blob), 32) if rng.random() < 0.6 else len(blob)
    at = int(rng.integers(0, (limit - 4) // 4 + 1)) * 4 + int(rng.integers(0, 4) if rng.random() < 0.2 else 0)
    at = min(at, len(blob) - 4)
    value = _choice(rng, HOSTILE_INTS)
    packed = struct.pack(_choice(rng, ["<I", ">I"]), value % 2**32)
    return blob[:at] + packed + blob[at + 4 :]


def binary_float(blob: bytes, rng: np.random.Generator) -> bytes:
    """A NaN, Inf or extreme float32/float64 written over the body."""
    if len(blob) < 8:
        return blob
    value = _choice(rng, _FLOAT_SPECIALS)
    packed = struct.pack(_choice(rng, ["<f", ">f", "<d", ">d"]), value)
    at = int(rng.integers(0, len(blob) - len(packed) + 1))
    return blob[:at] + packed + blob[at + len(packed) :]


def binary_ply_header(blob: bytes, rng: np.random.Generator) -> bytes:
    """A hostile edit of a binary PLY header: counts, types, or keywords."""
    end = blob.find(b"end_header")
    if end < 0:
        return blob
    header, body = blob[:end], blob[end:]
    edits = [(rb"uchar (u?int)", [b"uint \\1", b"int \\1", b"float \\1", b"char \\1"]),
             (rb"property float", [b"property double", b"property uchar", b"property list uchar float"]),
             (rb"element (\w+) \d+", [b"element \\1 0", b"element \\1 99999999999", b"element \\1 -3",
                                      b"element \\1 4294967296", b"element \\1 " + b"9" * 5000]),
             (rb"binary_(little|big)_endian", [b"binary_big_endian", b"binary_little_endian", b"ascii"]),
             (rb"vertex_indices", [b"vertex_index", b"indices"])]
    pattern, replacements = _choice(rng, edits)
    return re.sub(pattern, _choice(rng, replacements), header, count=1) + body


TEXT_MUTATIONS = [truncate, flip_bits, overwrite_bytes, replace_number, huge_count, insert_number,
                  duplicate_line, delete_line, swap_lines, huge_polygon, nan_token, empty, random_bytes]
BINARY_MUTATIONS = [truncate, flip_bits, overwrite_bytes, binary_int, binary_float, empty,
                    random_bytes]


# -- format-aware mutations: NPZ members and glTF JSON ------------------------------------------

def npy_member(shape_text: str, descr: str, payload: bytes) -> bytes:
    """Raw .npy bytes with a hand-written header (which may lie about the payload)."""
    header = f"{{'descr': '{descr}', 'fortran_order': False, 'shape': {shape_text}, }}"
    header = header.ljust(118) + "\n"
    return b"\x93NUMPY\x01\x00" + struct.pack("<H", len(header)) + header.encode("latin1") + payload


def _npz(members: dict[str, bytes | np.ndarray], compressed: bool) -> bytes:
    out = io.BytesIO()
    method = zipfile.ZIP_DEFLATED if compressed else zipfile.ZIP_STORED
    with zipfile.ZipFile(out, "w", compression=method) as archive:
        for name, value in members.items():
            if not isinstance(value, bytes):
                buffer = io.BytesIO()
                np.lib.format.write_array(buffer, np.asarray(value), allow_pickle=False)
                value = buffer.getvalue()
            archive.writestr(name + ".npy", value)
    return out.getvalue()


def npz_semantic(animation: bool, rng: np.random.Generator) -> bytes:
    """An archive whose arrays are hostile: missing, mistyped, misshapen, non-finite, out of
    range, or with headers claiming more than the member holds."""
    reference = CUBE.vertices.copy()
    frames = cube_animation().frames.copy()
    arrays: dict[str, bytes | np.ndarray] = (
        {"reference": reference, "faces": CUBE.faces.copy(), "frames": frames, "fps": np.float64(12)}
        if animation else {"vertices": reference, "faces": CUBE.faces.copy()})
    key = _choice(rng, sorted(arrays))
    value = arrays[key]
    how = int(rng.integers(12))
    if how == 0:
        del arrays[key]
    elif how == 1:
        arrays[key] = np.asarray(value).astype(_choice(rng, [np.int8, np.uint64, np.float16, np.complex64,
                                                            np.bool_, "U3", np.float32]))
    elif how == 2:
        arrays[key] = np.asarray(value).reshape(-1)[: int(rng.integers(0, 7))]
    elif how == 3 and np.asarray(value).dtype.kind == "f":
        flat = np.array(value, dtype=np.float64).reshape(-1)
        if flat.size:
            flat[int(rng.integers(flat.size))] = _choice(rng, [np.nan, np.inf, -np.inf, 1e308])
        arrays[key] = flat.reshape(np.shape(value))
    elif how == 4 and key == "faces":
        faces = np.array(value)
        faces.flat[int(rng.integers(faces.size))] = _choice(rng, [-1, 8, 2**31 - 1, 2**62, -2**63])
        arrays[key] = faces
    elif how == 5:
        shape = _choice(rng, ["(10**12, 3)", "(4611686018427387904, 3)", "(-1, 3)", "(8, 3, 0)",
                              "(0, 3)", "(2**40,)", "()", "(8, 'x')", "[8, 3]", "(1e3, 3)"])
        arrays[key] = npy_member(shape.replace("**", "**"), _choice(rng, ["<f8", "<i8", "|O", "<f4"]),
                                 rng.integers(0, 256, size=int(rng.integers(0, 256)),
                                              dtype=np.uint8).tobytes())
    elif how == 6:
        arrays[key] = npy_member(f"({_choice(rng, HOSTILE_INTS)}, 3)", "<f8",
                                 np.zeros(int(rng.integers(0, 40)) * 3).tobytes())
    elif how == 7 and animation:
        arrays["fps"] = np.array(_choice(rng, [np.nan, np.inf, 0.0, -24.0, 1e-300, 1e300]))
    elif how == 8 and animation:
        arrays["frames"] = frames[:, : int(rng.integers(0, 8))] if rng.random() < 0.5 else frames[:0]
    elif how == 9:
        arrays[key] = b"\x93NUMPY" + rng.integers(0, 256, size=int(rng.integers(0, 300)),
                                                   dtype=np.uint8).tobytes()
    elif how == 10:
        arrays["extra"] = npy_member("(10**15,)", "<f8", b"")
    else:
        arrays[key] = np.asarray(value)[..., :2] if np.ndim(value) else np.zeros((2, 3))
    return _npz(arrays, compressed=bool(rng.random() < 0.5))


HOSTILE_JSON = [-1, 0, 1, 2, 3, 5, 4, 2**31, 2**53 + 1, 10**30, -10**30, 1.5, 1e308, float("nan"),
                float("inf"), float("-inf"), "0", "", None, True, False, [], [0], {}, {"a": 1}]


def _json_leaves(value, path=()) -> Iterator[tuple]:
    yield path
    if isinstance(value, dict):
        for key, item in value.items():
            yield from _json_leaves(item, (*path, key))
    elif isinstance(value, list):
        for index, item in enumerate(value[:6]):
            yield from _json_leaves(item, (*path, index))


def glb_semantic(blob: bytes, rng: np.random.Generator) -> bytes:
    """A .glb whose JSON has one field (or a few) set to a hostile value, lengths kept right."""
    json_length = struct.unpack_from("<I", blob, 12)[0]
    document = json.loads(blob[20 : 20 + json_length])
    binary = blob[20 + json_length :]
    for _ in range(int(rng.integers(1, 3))):
        paths = [p for p in _json_leaves(document) if p]
        target = _choice(rng, paths)
        holder = document
        for step in target[:-1]:
            holder = holder[step]
        if rng.random() < 0.1 and isinstance(holder, dict):
            del holder[target[-1]]
        else:
            holder[target[-1]] = _choice(rng, HOSTILE_JSON)
    text = json.dumps(document).encode()
    text += b" " * (-len(text) % 4)
    body = struct.pack("<II", len(text), 0x4E4F534A) + text + binary
    return struct.pack("<4sII", b"glTF", 2, 12 + len(body)) + body


# -- cases and the harness --------------------------------------------------------------------

@dataclass(frozen=True)
class Case:
    """One hostile input: a file (or a sequence's files) for a format class."""

    format: str
    label: str  # sample index, mutation and seed, to reproduce the case
    files: dict[str, bytes]  # name -> content; one file except for sequences


def _mutations_for(name: str) -> list[Callable[[bytes, np.random.Generator], bytes]]:
    if name in ("obj", "off", "ply-ascii", "markers", "markers-unbounded"):
        return TEXT_MUTATIONS
    if name == "ply-binary":
        return [*BINARY_MUTATIONS, binary_ply_header, binary_ply_header, huge_count]
    if name.startswith("npz"):
        return [*BINARY_MUTATIONS, "npz", "npz", "npz", "npz"]
    if name == "glb":
        return [*BINARY_MUTATIONS, "glb", "glb", "glb", "glb"]
    return BINARY_MUTATIONS


def mutate(name: str, blob: bytes, rng: np.random.Generator) -> tuple[str, bytes]:
    """Apply one (sometimes two) seeded mutations suited to the format class."""
    mutation = _choice(rng, _mutations_for(name))
    if mutation == "npz":
        return "npz-arrays", npz_semantic(name == "npz-animation", rng)
    if mutation == "glb":
        return "glb-json", glb_semantic(blob, rng)
    blob = mutation(blob, rng)
    label = mutation.__name__
    if rng.random() < 0.15:
        second = _choice(rng, [m for m in _mutations_for(name) if callable(m)])
        blob, label = second(blob, rng), f"{label}+{second.__name__}"
    return label, blob


def cases(name: str, originals: list[bytes], count: int, seed: int) -> Iterator[Case]:
    """``count`` hostile files of one format class derived from its valid samples.

    Parameters
    ----------
    name : the format class
    originals : valid sample files of that class
    count : int, cases to make
    seed : int; case i uses the seed (seed, i)
    """
    suffix = FORMAT_CLASSES[name].suffix
    for i in range(count):
        rng = np.random.default_rng([seed, i])
        sample = int(rng.integers(len(originals)))
        label, blob = mutate(name, originals[sample], rng)
        yield Case(name, f"sample {sample} {label} seed ({seed}, {i})", {f"case{suffix}": blob})


def sequence_cases(originals: list[dict[str, bytes]], count: int, seed: int) -> Iterator[Case]:
    """Frame sequences with one file mutated, a frame of another shape, or files removed."""
    for i in range(count):
        rng = np.random.default_rng([seed, i])
        sample = int(rng.integers(len(originals)))
        files = dict(originals[sample])
        names = sorted(files)
        victim = _choice(rng, names)
        how = int(rng.integers(6))
        if how == 0:
            for name in names[: int(rng.integers(len(names) + 1))]:
                del files[name]
            label = "removed"
        elif how == 1:
            other = names[0] if victim != names[0] else names[-1]
            files[victim] = files[other][: len(files[other]) // 2] + files[victim][len(files[victim]) // 2:]
            label = "spliced"
        else:
            fmt = "obj" if victim.endswith(".obj") else "ply-binary"
            label, files[victim] = mutate(fmt, files[victim], rng)
        yield Case("sequence", f"sample {sample} {victim} {label} seed ({seed}, {i})", files)


class Hang(BaseException):
    """Raised by the harness's timer inside a reader that ran past its limit."""


def _alarm(signum, frame) -> None:
    raise Hang()


@dataclass
class Tally:
    """Outcomes per format class, the slowest case, and the failures."""

    counts: dict[str, Counter] = field(default_factory=dict)
    slowest: tuple[float, str] = (0.0, "")
    failures: list[str] = field(default_factory=list)

    def add(self, case: Case, outcome: str, seconds: float, detail: str) -> None:
        self.counts.setdefault(case.format, Counter())[outcome] += 1
        if seconds > self.slowest[0]:
            self.slowest = (seconds, f"{case.format} {case.label}")
        if outcome in ("traceback", "hang"):
            self.failures.append(f"{case.format} {case.label}: {outcome}: {detail}")

    def table(self) -> str:
        lines = [f"{'format':18} {'cases':>6} {'valid':>6} {'rejected':>8} {'tracebacks':>10} {'hangs':>5}"]
        total = Counter()
        for name, counts in self.counts.items():
            total += counts
            lines.append(self._row(name, counts))
        lines.append(self._row("all", total))
        lines.append(f"slowest case: {self.slowest[0]:.3f} s ({self.slowest[1]})")
        return "\n".join(lines)

    @staticmethod
    def _row(name: str, counts: Counter) -> str:
        return (f"{name:18} {sum(counts.values()):6d} {counts['valid']:6d} {counts['rejected']:8d} "
                f"{counts['traceback']:10d} {counts['hang']:5d}")

    def summary(self) -> str:
        total = Counter()
        for counts in self.counts.values():
            total += counts
        return (f"hostile files: {sum(total.values())} cases in {len(self.counts)} format classes, "
                f"{total['valid']} valid, {total['rejected']} rejected, {total['traceback']} tracebacks, "
                f"{total['hang']} hangs; slowest {self.slowest[0]:.3f} s")


def run_case(
    case: Case, folder: Path, limit: float, tally: Tally, classes: dict | None = None
) -> None:
    """Write a case's files into ``folder``, read them under a time limit, and tally the outcome.

    Parameters
    ----------
    case : the hostile input
    folder : an empty scratch folder for it
    limit : float, seconds of wall clock the reader may take
    tally : where the outcome goes
    classes : the format classes (default :data:`FORMAT_CLASSES`, over the cube)
    """
    for name, content in case.files.items():
        (folder / name).write_bytes(content)
    path = folder if case.format == "sequence" else folder / next(iter(case.files))
    reader = (classes or FORMAT_CLASSES)[case.format]
    previous = signal.signal(signal.SIGALRM, _alarm)
    signal.setitimer(signal.ITIMER_REAL, limit)
    start = time.perf_counter()
    try:
        try:
            result = reader.read(path)
        finally:
            signal.setitimer(signal.ITIMER_REAL, 0)
        seconds = time.perf_counter() - start
        problem = reader.check(result)
        outcome, detail = ("traceback", f"unusable result: {problem}") if problem else ("valid", "")
    except Hang:
        seconds, outcome, detail = time.perf_counter() - start, "hang", f"over {limit} s"
    except InvalidInput as error:
        seconds = time.perf_counter() - start
        named = path.name in str(error) or any(n in str(error) for n in case.files)
        outcome, detail = ("rejected", "") if named else ("traceback", f"message names no file: {error}")
    except Exception as error:  # noqa: BLE001 - any other exception is what the suite looks for
        seconds, outcome = time.perf_counter() - start, "traceback"
        detail = f"{type(error).__name__}: {str(error)[:300]}"
    finally:
        signal.signal(signal.SIGALRM, previous)
    if seconds > limit:
        outcome, detail = "hang", f"{seconds:.1f} s, over {limit} s"
    tally.add(case, outcome, seconds, detail)
