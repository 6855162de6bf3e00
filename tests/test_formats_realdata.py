"""Readers on the real meshes in ../shared/data (slow; skipped when the data is absent)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from animsynth.nodes.formats import read_animation, read_markers, read_mesh, write_animation

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"

pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(not DATA.is_dir(), reason=f"real data folder {DATA} is absent"),
]


@pytest.mark.parametrize("path, n_vertices, n_faces", [
    ("horse-camel/horse/horse-reference.obj", 8431, 16843),
    ("horse-camel/horse/horse-07.obj", 8431, 16843),
    ("horse-camel/camel/camel-reference.obj", 21887, 43814),
    ("horse-camel/camel/camel-03.obj", 21887, 43814),
])
def test_sumner_obj_files_keep_exact_vertex_and_face_counts(path, n_vertices, n_faces):
    mesh = read_mesh(DATA / path)
    assert (mesh.n_vertices, mesh.n_faces) == (n_vertices, n_faces)
    # The first 'v' line is the first vertex: order is the file's.
    first = next(line for line in (DATA / path).read_text().splitlines() if line.startswith("v "))
    np.testing.assert_array_equal(mesh.vertices[0], [float(t) for t in first.split()[1:4]])


def test_elephant_gallop_npz_loads():
    gallop = read_animation(DATA / "gallop" / "elephant-gallop.npz")
    assert gallop.frames.shape == (48, 42321, 3)
    assert gallop.reference.n_faces == 84638


def test_horse_gallop_matches_horse_reference_connectivity():
    gallop = read_animation(DATA / "gallop" / "horse-gallop.npz")
    horse = read_mesh(DATA / "horse-camel" / "horse" / "horse-reference.obj")
    np.testing.assert_array_equal(gallop.reference.faces, horse.faces)


def test_horse_folder_is_a_sequence_with_its_reference_file():
    poses = read_animation(DATA / "horse-camel" / "horse")
    assert poses.n_frames == 10
    first = read_mesh(DATA / "horse-camel" / "horse" / "horse-01.obj")
    np.testing.assert_array_equal(poses.frames[0], first.vertices)
    reference = read_mesh(DATA / "horse-camel" / "horse" / "horse-reference.obj")
    np.testing.assert_array_equal(poses.reference.vertices, reference.vertices)


@pytest.mark.parametrize("name, count", [("markers-horse-camel-107.txt", 107),
                                          ("markers-horse-camel-17.txt", 17)])
def test_marker_files_fit_horse_and_camel(name, count):
    markers = read_markers(DATA / "horse-camel" / name, n_source=8431, n_target=21887)
    assert markers.shape == (count, 2)


@pytest.mark.parametrize("name", ["e.glb", "e.pc2", "e.mdd", "e.npz"])
def test_elephant_round_trips_through_animation_writers(tmp_path, name):
    gallop = read_animation(DATA / "gallop" / "elephant-gallop.npz")
    write_animation(tmp_path / name, gallop)
    reference = gallop.reference if name.endswith((".pc2", ".mdd")) else None
    back = read_animation(tmp_path / name, reference=reference)
    np.testing.assert_allclose(back.frames, gallop.frames, atol=1e-5)
