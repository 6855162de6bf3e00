"""The embedded default: graphs/monster.json, the paper's Figure 1 on procedural creatures."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import animsynth.nodes.steps  # noqa: F401  (registers the node types)
from animsynth.graph import load_graph
from animsynth.nodes.formats import read_animation
from animsynth.nodes.kernels.gradients import deformation_gradients
from animsynth.nodes.kernels.mesh import face_adjacency, face_normals
from animsynth.runtime import Session

MONSTER = Path(__file__).resolve().parents[1] / "graphs" / "monster.json"
LAYERS = ("wings", "legs", "arms")


@pytest.fixture(scope="module")
def monster():
    graph = load_graph(MONSTER)
    targets = ["animation", *(f"{n}_{part}" for n in LAYERS for part in ("weights", "mapped"))]
    result = Session(graph, cache_dir=False).run(targets=targets)
    assert result.ok, [str(f) for f in result.failures]
    return result


def test_each_region_follows_its_own_source(monster):
    animation = monster["animation"]
    mesh = animation.reference
    made = deformation_gradients(mesh.vertices, mesh.faces, animation.frames)
    for name in LAYERS:
        region = monster[f"{name}_weights"] == 1
        others = [monster[f"{o}_weights"] for o in LAYERS if o != name]
        only = region & np.all([w == 0 for w in others], axis=0)
        assert only.sum() > 100, f"{name}: too few faces to judge"
        wanted = monster[f"{name}_mapped"].matrices[:, only]
        # Eq. 6 is a least-squares fit: the region's gradients follow its source's
        # closely, far better than the rest pose (the identity) does.
        error = np.linalg.norm(made[:, only] - wanted, axis=(2, 3)).mean()
        still = np.linalg.norm(np.eye(3) - wanted, axis=(2, 3)).mean()
        assert error < 0.25 * still, f"{name}: gradient error {error:.3f} vs motion {still:.3f}"


def test_the_seams_blend_without_flipped_faces(monster):
    animation = monster["animation"]
    mesh = animation.reference
    weights = np.array([monster[f"{n}_weights"] for n in LAYERS])
    seams = ((weights > 0) & (weights < 1)).any(axis=0)
    assert seams.sum() > 100
    gradients = deformation_gradients(mesh.vertices, mesh.faces, animation.frames)
    # A face turned inside out has a gradient of negative determinant.
    assert (np.linalg.det(gradients[:, seams]) > 0).all()
    # Nor may the animation crease the seams: the angle between neighbouring faces'
    # normals changes little there (a fold would turn it by about 180 degrees).
    pairs = face_adjacency(mesh.faces)
    at_seams = seams[pairs[:, 0]] | seams[pairs[:, 1]]

    def normal_angles(vertices):
        normals = face_normals(vertices, mesh.faces)
        cos = np.einsum("ij,ij->i", normals[pairs[:, 0]], normals[pairs[:, 1]])
        return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))

    rest = normal_angles(mesh.vertices)
    for frame in animation.frames:
        assert (normal_angles(frame) - rest)[at_seams].max() < 60.0
    assert np.isfinite(animation.frames).all()


def test_the_three_sources_move_their_regions_and_the_body_breathes(monster):
    animation = monster["animation"]
    motion = np.linalg.norm(animation.frames - animation.reference.vertices, axis=2).max(axis=0)
    faces = animation.reference.faces
    for name in LAYERS:
        region = np.unique(faces[monster[f"{name}_weights"] == 1])
        assert np.percentile(motion[region], 90) > 0.15, name
    untouched = np.all([monster[f"{n}_weights"] == 0 for n in LAYERS], axis=0)
    body = np.unique(faces[untouched])
    assert 0 < np.median(motion[body]) < 0.1


def test_demo_command_writes_the_animation_files(tmp_path):
    run = subprocess.run([sys.executable, "-m", "animsynth.runtime.cli", "demo", "--out",
                          str(tmp_path / "demo"), "--no-cache"], capture_output=True, text=True,
                         timeout=600)
    assert run.returncode == 0, run.stderr
    for name in ("monster.npz", "monster.glb", "monster.pc2", "monster-reference.obj",
                 "monster-filmstrip.png",
                 "monster.gif", "bird-indicator.png", "monster-legs-partition.png",
                 "bird-monster-warp.png"):
        assert (tmp_path / "demo" / name).stat().st_size > 1000
        assert name in run.stdout
    played = read_animation(tmp_path / "demo" / "monster.glb")
    assert played.n_frames == 48
    cached = read_animation(tmp_path / "demo" / "monster.pc2",  # the point cache's own mesh
                            reference=tmp_path / "demo" / "monster-reference.obj")
    assert cached.n_frames == 48 and abs(cached.frames - played.frames).max() < 1e-4
    from PIL import Image

    with Image.open(tmp_path / "demo" / "monster.gif") as movie:
        assert movie.n_frames == 24  # every other frame
    with Image.open(tmp_path / "demo" / "monster-filmstrip.png") as strip:
        pixels = np.asarray(strip.convert("L"), dtype=float)
        assert strip.width > 2 * strip.height / 2 and pixels.std() > 10  # panels, not blank
