"""Hostile files: every reader returns a usable value or raises one InvalidInput, quickly,
in memory bounded by the file's size; and every writer stores what it is given at a
precision that holds its shape.

The seeded campaign (:mod:`hostile`) derives ``CASES_PER_CLASS`` corrupted files per
format class from small valid files this test writes, and reads each in-process under
a ``LIMIT``-second timer. Set ``HOSTILE_SEED`` to explore other cases; a failure names
the class, sample, mutation and seed that reproduce it. Run with ``-s`` for the table.
"""

from __future__ import annotations

import os
import shutil
import time
import tracemalloc
import warnings

import hostile
import numpy as np
import pytest

from animsynth.nodes.formats import read_animation, read_markers, read_mesh, write_animation, write_mesh
from animsynth.nodes.formats.common import FLOAT32_TOLERANCE, PrecisionWarning
from animsynth.nodes.formats.gltf import read_glb
from animsynth.nodes.formats.text import MAX_NUMBER_LENGTH, tokenize
from animsynth.nodes.kernels.errors import InvalidInput
from animsynth.nodes.kernels.mesh import Animation, Mesh, bounding_box_diagonal

CASES_PER_CLASS = 600  # 12 classes: 7,200 cases, a few seconds
REAL_CASES_PER_CLASS = 120  # on the real files: 1,440 cases, about a minute
LIMIT = 20.0  # seconds per case; generous, so that a busy machine never fails it
SEED = int(os.environ.get("HOSTILE_SEED", "17"))
EPS32 = float(np.finfo(np.float32).eps)


def run_campaign(samples: dict, sequences: list, classes: dict, per_class: int, scratch) -> hostile.Tally:
    """Every format class's cases, each in an empty folder of ``scratch``."""
    tally = hostile.Tally()
    generators = [hostile.cases(name, originals, per_class, SEED) for name, originals in samples.items()]
    generators.append(hostile.sequence_cases(sequences, per_class, SEED))
    for number, case in enumerate(c for generator in generators for c in generator):
        folder = scratch / f"case{number}"
        folder.mkdir()
        hostile.run_case(case, folder, LIMIT, tally, classes)
        shutil.rmtree(folder)
    return tally


def report(tally: hostile.Tally, request) -> None:
    """The table (shown with -s) and a one-line summary in the terminal output."""
    print("\n" + tally.table())
    hostile.SUMMARY_LINES.append(tally.summary())


def test_hostile_files_are_read_or_rejected_cleanly_and_quickly(tmp_path, request):
    samples = hostile.samples(tmp_path)
    sequences = hostile.sequence_samples(tmp_path)
    scratch = tmp_path / "cases"
    scratch.mkdir()
    tally = run_campaign(samples, sequences, hostile.FORMAT_CLASSES, CASES_PER_CLASS, scratch)
    report(tally, request)
    assert not tally.failures, "\n".join(tally.failures[:20])
    assert set(tally.counts) == set(hostile.FORMAT_CLASSES)
    for name, counts in tally.counts.items():
        # Each class both reads some corrupted files (harmless damage) and rejects others.
        assert counts["valid"] > 0 and counts["rejected"] > 0, (name, counts)


@pytest.mark.slow
def test_hostile_files_derived_from_the_real_data(data_dir, tmp_path, request):
    samples, sequences, reference = hostile.real_samples(data_dir, tmp_path)
    classes = hostile.format_classes(reference, 8431, 21887)
    scratch = tmp_path / "cases"
    scratch.mkdir()
    tally = run_campaign(samples, sequences, classes, REAL_CASES_PER_CLASS, scratch)
    report(tally, request)
    assert not tally.failures, "\n".join(tally.failures[:20])


# -- the campaign's findings, one by one ----------------------------------------------------------

def _with_number(text: bytes, number: bytes) -> tuple[bytes, int]:
    """``text`` with the last value of the line a third into it replaced by ``number``,
    and that line's number."""
    lines = text.split(b"\n")
    at = len(lines) // 3
    lines[at] = lines[at].rsplit(b" ", 1)[0] + b" " + number
    return b"\n".join(lines), at + 1


def _horse_like(n: int = 20_000) -> Mesh:
    """A mesh of about the horse's size: a strip of 2n triangles over 2n + 2 vertices."""
    x = np.repeat(np.arange(n + 1.0), 2) / n
    vertices = np.stack([x, np.tile([0.0, 1.0], n + 1), np.sin(7 * x)], axis=1)
    i = 2 * np.arange(n)
    faces = np.concatenate([np.stack([i, i + 2, i + 1], 1), np.stack([i + 1, i + 2, i + 3], 1)])
    return Mesh(vertices, faces)


@pytest.mark.parametrize("suffix", [".obj", ".ply", ".off", ".txt"])
def test_a_100000_digit_number_is_rejected_quickly_in_memory_bounded_by_the_file(tmp_path, suffix):
    mesh = _horse_like()
    if suffix == ".ply":
        text = hostile.ply_ascii(mesh)
    elif suffix == ".off":
        text = hostile.off(mesh)
    elif suffix == ".obj":
        write_mesh(tmp_path / "m.obj", mesh)
        text = (tmp_path / "m.obj").read_bytes()
    else:
        text = b"".join(b"%d %d\n" % (i, i) for i in range(100_000))
    path = tmp_path / f"long{suffix}"
    text, line = _with_number(text, b"7" * 100_000)
    path.write_bytes(text)
    tracemalloc.start()
    start = time.perf_counter()
    try:
        with pytest.raises(InvalidInput, match=rf"long{suffix}: line {line}: .* is 100000 characters long"):
            read_markers(path) if suffix == ".txt" else read_mesh(path)
        seconds = time.perf_counter() - start
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    size = path.stat().st_size
    print(f"{suffix}: {size / 1e6:.2f} MB file, {seconds:.2f} s, peak {peak / 1e6:.1f} MB")
    assert seconds < 5
    assert peak < 64 * size  # before: tokens times the longest token, 5 to 9 GB


def test_numbers_are_parsed_exactly_at_every_length_up_to_the_limit(tmp_path):
    rng = np.random.default_rng(5)
    values = rng.normal(size=200) * 10.0 ** rng.integers(-30, 30, size=200)
    tokens = [repr(float(v)) for v in values]
    tokens += ["0" * (length - 3) + "1.5" for length in (4, 8, 9, 16, 17, 33, 64, 65, MAX_NUMBER_LENGTH)]
    parsed = tokenize(" ".join(tokens).encode(), "t", comments=False)
    result = parsed.parse(np.arange(len(tokens)), np.float64, "value")
    np.testing.assert_array_equal(result, [float(t) for t in tokens])
    too_long = tokenize(b"1 " + b"2" * (MAX_NUMBER_LENGTH + 1), "t.txt", comments=False)
    with pytest.raises(InvalidInput, match=r"t.txt: line 1: value '2+\.\.\.' is 129 characters long"):
        too_long.parse(np.arange(2), np.float64, "value")


def test_the_first_bad_number_is_named_whatever_the_lengths_around_it(tmp_path):
    path = tmp_path / "m.obj"
    path.write_text("v 0 0 0\nv 1.00000000000000000 0 0\nv 0 1 1x\nv 0 0 -\nf 1 2 3\n")
    with pytest.raises(InvalidInput, match=r"m.obj: line 3: vertex coordinate '1x'"):
        read_mesh(path)


def test_a_nul_byte_inside_a_number_is_not_ignored(tmp_path):
    path = tmp_path / "m.off"
    path.write_bytes(b"OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\x00\n3 0 1 2\n")
    with pytest.raises(InvalidInput, match=r"m.off: line 5: vertex coordinate"):
        read_mesh(path)


@pytest.mark.parametrize("reader", [read_mesh, read_markers, read_animation])
@pytest.mark.parametrize("suffix", [".obj", ".ply", ".off", ".npz", ".glb", ".txt", ".pc2"])
@pytest.mark.parametrize("kind", ["fifo", "/dev/zero"])
def test_a_fifo_or_device_is_refused_at_once(tmp_path, reader, suffix, kind):
    path = tmp_path / f"special{suffix}"
    if kind == "fifo":
        os.mkfifo(path)
    else:
        path.symlink_to("/dev/zero")
    start = time.perf_counter()
    with pytest.raises(InvalidInput, match=rf"special{suffix}"):
        if reader is read_animation:
            reader(path, reference=hostile.CUBE) if suffix == ".pc2" else reader(path)
        else:
            reader(path)
    assert time.perf_counter() - start < 1


def test_a_ply_element_of_no_properties_may_claim_any_count(tmp_path):
    text = hostile.PLY_ASCII_POLYGONS.replace(b"element edge 1", b"element nothing 999999999999999999\n"
                                              b"element edge 1")
    path = tmp_path / "m.ply"
    path.write_bytes(text)
    start = time.perf_counter()
    mesh = read_mesh(path)
    assert time.perf_counter() - start < 1 and mesh.n_faces == 12


def test_a_ply_polygon_claiming_billions_of_corners_is_named(tmp_path):
    text = hostile.PLY_ASCII_POLYGONS.replace(b"\n4 4 5 6 7\n", b"\n4000000000 4 5 6 7\n")
    path = tmp_path / "m.ply"
    path.write_bytes(text)
    with pytest.raises(InvalidInput, match=r"m.ply: element 'face' row 2 \(line 25\) runs past the end"):
        read_mesh(path)


def test_obj_indices_beyond_int64_are_named(tmp_path):
    path = tmp_path / "m.obj"
    path.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 99999999999999999999999\n")
    with pytest.raises(InvalidInput, match=r"m.obj: line 4: vertex index '9+' is not a valid number"):
        read_mesh(path)


def test_glb_targets_that_all_reuse_one_accessor_are_refused_before_allocating(tmp_path):
    path = tmp_path / "a.glb"
    write_animation(path, hostile.cube_animation())
    blob = path.read_bytes()
    document = hostile.json.loads(blob[20 : 20 + int.from_bytes(blob[12:16], "little")])
    document["meshes"][0]["primitives"][0]["targets"] = [{"POSITION": 2}] * 100_000
    text = hostile.json.dumps(document).encode()
    text += b" " * (-len(text) % 4)
    binary = blob[20 + int.from_bytes(blob[12:16], "little"):]
    body = hostile.struct.pack("<II", len(text), 0x4E4F534A) + text + binary
    path.write_bytes(hostile.struct.pack("<4sII", b"glTF", 2, 12 + len(body)) + body)
    with pytest.raises(InvalidInput, match=r"a.glb: field 'meshes\[0\].primitives\[0\].targets': "
                                           r"100000 targets of 8 vertices need 9600000 bytes"):
        read_glb(path)


@pytest.mark.parametrize(("times", "message"), [
    ([0.0, np.nan, 2.0], r"field 'time': frame time 1 is nan"),
    ([0.0, 1e30, 2e30], r"span 2e\+30 s, which implies 1e-30 frames per second"),
])
def test_mdd_frame_times_that_imply_no_usable_rate_are_named(tmp_path, times, message):
    path = tmp_path / "a.mdd"
    k, n = 3, hostile.CUBE.n_vertices
    frames = np.stack([hostile.CUBE.vertices] * k).astype(">f4")
    path.write_bytes(hostile.struct.pack(">ii", k, n) + np.array(times, ">f4").tobytes() + frames.tobytes())
    with pytest.raises(InvalidInput, match=message):
        read_animation(path, reference=hostile.CUBE)


@pytest.mark.parametrize(("fps", "message"), [(np.nan, "is nan"), (0.0, "is 0.0"), (-24.0, "is -24.0")])
def test_an_npz_fps_that_is_not_a_rate_is_named(tmp_path, fps, message):
    animation = hostile.cube_animation()
    path = tmp_path / "a.npz"
    np.savez(path, reference=animation.reference.vertices, faces=animation.reference.faces,
             frames=animation.frames, fps=fps)
    with pytest.raises(InvalidInput, match=rf"a.npz: array 'fps' {message}, expected frames per second"):
        read_animation(path)


# -- precision of the writers ---------------------------------------------------------------------

def _blob(offset: float) -> Animation:
    """A lumpy sphere of 162 vertices (float64 coordinates no float32 holds), moved by
    ``offset`` on every axis, bending a little more in each of 4 frames."""
    rng = np.random.default_rng(3)
    points = rng.normal(size=(162, 3))
    points /= np.linalg.norm(points, axis=1, keepdims=True)
    from scipy.spatial import ConvexHull

    faces = ConvexHull(points).simplices
    vertices = points * (1 + 0.1 * rng.random((162, 1)))
    bend = 0.05 * np.arange(4)[:, None] * vertices[None, :, 0] ** 2
    frames = vertices + np.stack([np.zeros_like(bend), bend, np.zeros_like(bend)], axis=-1)
    return Animation(Mesh(vertices + offset, faces), frames + offset, fps=24.0)


MESH_WRITERS = ["m.obj", "m.ply", "m.npz"]
ANIMATION_WRITERS = ["a.npz", "a.glb", "frames/f_####.obj", "frames/f_####.ply"]


def _relative_error(result: np.ndarray, expected: np.ndarray, size: float) -> float:
    return float(np.abs(result - expected).max()) / size


@pytest.mark.parametrize("name", MESH_WRITERS)
def test_a_mesh_translated_by_1e7_keeps_its_shape_through_every_mesh_writer(tmp_path, name):
    mesh = _blob(1e7).reference
    size = bounding_box_diagonal(mesh.vertices)
    write_mesh(tmp_path / name, mesh)
    back = read_mesh(tmp_path / name)
    error = _relative_error(back.vertices, mesh.vertices, size)
    print(f"{name}: error {error:.2e} of the diagonal")
    assert error <= EPS32  # before: 0.338 (float32 quantized it at 1e7)
    np.testing.assert_array_equal(back.faces, mesh.faces)


@pytest.mark.parametrize("name", ANIMATION_WRITERS)
def test_an_animation_translated_by_1e7_keeps_its_shape_through_every_animation_writer(tmp_path, name):
    animation = _blob(1e7)
    size = bounding_box_diagonal(animation.reference.vertices)
    with warnings.catch_warnings():
        warnings.simplefilter("error", PrecisionWarning)
        write_animation(tmp_path / name, animation)
    back = read_animation(tmp_path / name)
    error = _relative_error(back.frames, animation.frames, size)
    print(f"{name}: error {error:.2e} of the diagonal")
    assert error <= EPS32
    assert _relative_error(back.reference.vertices, animation.reference.vertices, size) <= EPS32


@pytest.mark.parametrize("name", ["a.pc2", "a.mdd"])
def test_float32_only_point_caches_warn_when_float32_changes_the_shape(tmp_path, name):
    animation = _blob(1e7)
    size = bounding_box_diagonal(animation.reference.vertices)
    with pytest.warns(PrecisionWarning, match=rf"{name}: this format stores float32 only, which "
                                              r"moves vertices by up to 0\.5 "):
        write_animation(tmp_path / name, animation)
    back = read_animation(tmp_path / name, reference=animation.reference)
    # What float32 does at 1e7, and what the warning said.
    assert 0.1 < _relative_error(back.frames, animation.frames, size) < 1


@pytest.mark.parametrize("name", [*MESH_WRITERS, *ANIMATION_WRITERS, "a.pc2", "a.mdd"])
def test_near_the_origin_every_writer_stores_float32_within_the_tolerance(tmp_path, name):
    animation = _blob(3.0)  # within a few sizes of the origin: float32 holds it
    size = bounding_box_diagonal(animation.reference.vertices)
    with warnings.catch_warnings():
        warnings.simplefilter("error", PrecisionWarning)
        if name.startswith("m."):
            write_mesh(tmp_path / name, animation.reference)
            written, back = animation.reference.vertices, read_mesh(tmp_path / name).vertices
        else:
            write_animation(tmp_path / name, animation)
            reference = animation.reference if name.endswith((".pc2", ".mdd")) else None
            written, back = animation.frames, read_animation(tmp_path / name, reference=reference).frames
    error = _relative_error(back, written, size)
    assert 0 < error <= FLOAT32_TOLERANCE  # float32: changed, but within the tolerance


def test_npz_ply_and_glb_keep_the_published_float32_layout_near_the_origin(tmp_path):
    animation = _blob(0.0)
    write_mesh(tmp_path / "m.ply", animation.reference)
    write_mesh(tmp_path / "m.npz", animation.reference)
    write_animation(tmp_path / "a.npz", animation)
    write_animation(tmp_path / "a.glb", animation)
    assert b"property float x\n" in (tmp_path / "m.ply").read_bytes()[:300]
    assert np.load(tmp_path / "m.npz")["vertices"].dtype == np.float32
    assert np.load(tmp_path / "a.npz")["frames"].dtype == np.float32
    assert b'"translation"' not in (tmp_path / "a.glb").read_bytes()
    far = _blob(1e7)
    write_mesh(tmp_path / "far.ply", far.reference)
    write_animation(tmp_path / "far.npz", far)
    write_animation(tmp_path / "far.glb", far)
    assert b"property double x\n" in (tmp_path / "far.ply").read_bytes()[:300]
    assert np.load(tmp_path / "far.npz")["frames"].dtype == np.float64
    assert b'"translation"' in (tmp_path / "far.glb").read_bytes()


def test_obj_reads_back_exactly_at_the_precision_its_docstring_promises(tmp_path):
    near, far = _blob(0.5).reference, _blob(1e7).reference
    write_mesh(tmp_path / "near.obj", near)
    write_mesh(tmp_path / "far.obj", far)
    # Near the origin: float32 values, 9 digits; rounding what is read to float32 gives them back.
    np.testing.assert_array_equal(read_mesh(tmp_path / "near.obj").vertices.astype(np.float32),
                                  near.vertices.astype(np.float32))
    # Far from it: float64 values, 17 digits, read back exactly.
    np.testing.assert_array_equal(read_mesh(tmp_path / "far.obj").vertices, far.vertices)
