"""Regional synthesis on real meshes: graphs/camel-layered.json, with its defaults, on
Sumner's camel (the horse gallop on the legs, the horse poses on the head).

Slow: it reads ../shared/data and runs two whole pipelines (about a minute).
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import animsynth.nodes.steps  # noqa: F401  (registers the node types)
from animsynth.graph.fileformat import load_graph
from animsynth.nodes.kernels.gradients import deformation_gradients
from animsynth.nodes.kernels.mesh import bounding_box_diagonal, face_normals
from animsynth.nodes.kernels.rotations import polar_rotations
from animsynth.runtime import Session

GRAPHS = Path(__file__).resolve().parents[1] / "graphs"
GALLOP = "../../shared/data/gallop/horse-gallop.npz"
HUMP = [[0.0, 0.86, -0.15, 0.06]]  # a region the gallop barely moves

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """The layered graph and the plain gallop -> camel transfer, in one cache."""
    if not (GRAPHS.parent.parent / "shared" / "data").is_dir():
        pytest.skip("real data not found at ../shared/data")
    cache = tmp_path_factory.mktemp("cache")
    layered = Session(load_graph(GRAPHS / "camel-layered.json"), cache_dir=cache)
    plain = Session(load_graph(GRAPHS / "horse-camel.json", [("source", "path", GALLOP)]),
                    cache_dir=cache)
    return layered.run(), plain.run()


def rotation_angles(first: np.ndarray, second: np.ndarray) -> np.ndarray:
    """Degrees between the rotations of two (..., 3, 3) gradient fields, face by face.

    >>> turn = np.array([[0.0, -1, 0], [1, 0, 0], [0, 0, 1]])  # 90 degrees about z
    >>> rotation_angles(np.eye(3)[None], turn[None]).round(6)
    array([90.])
    """
    dot = np.abs(np.sum(polar_rotations(first) * polar_rotations(second), axis=-1))  # q ~ -q
    return np.degrees(2 * np.arccos(np.clip(dot, 0, 1)))


def folded(animation, faces: np.ndarray) -> np.ndarray:
    """How many of ``faces`` (a bool mask) have a normal turned more than 90 degrees from
    the rest pose, per frame."""
    rest = face_normals(animation.reference.vertices, animation.reference.faces)
    normals = np.stack([face_normals(f, animation.reference.faces) for f in animation.frames])
    return (np.einsum("kfi,fi->kf", normals, rest) < 0)[:, faces].sum(axis=1)


def test_the_default_partition_cuts_the_legs_and_no_part_dominates(runs):
    layered, _ = runs
    parts = layered["legs_partition"].parts
    sizes = np.bincount(parts[parts >= 0])
    assert sizes.max() <= len(parts) / 3  # a scribble can select the parts it covers
    legs = layered["legs_scribble"]
    assert len(np.unique(parts[legs & (parts >= 0)])) >= 8  # several parts, over 4 legs


def test_each_scribble_selects_and_nothing_warns(runs):
    layered, _ = runs
    assert layered.ok
    assert layered["legs_selection"].sum() > 0 and layered["head_selection"].sum() > 0
    warnings = {r["id"]: r["warnings"] for r in layered.report["nodes"] if r["warnings"]}
    assert warnings == {}


def test_the_legs_deform_like_the_plain_transfer_and_the_rest_stays(runs):
    layered, plain = runs
    result, reference = layered["animation"], plain["transfer"]
    mesh = result.reference
    assert np.isfinite(result.frames).all()
    legs = (layered["legs_weights"] == 1) & (layered["head_weights"] == 0)
    frames = min(result.n_frames, reference.n_frames)
    ours = deformation_gradients(mesh.vertices, mesh.faces, result.frames[:frames])
    theirs = deformation_gradients(mesh.vertices, mesh.faces, reference.frames[:frames])
    assert np.median(rotation_angles(ours[:, legs], theirs[:, legs])) <= 2.0
    still = (layered["legs_weights"] == 0) & (layered["head_weights"] == 0)
    vertices = np.unique(mesh.faces[still])
    drift = np.abs(result.frames[:, vertices] - mesh.vertices[vertices]).max()
    assert drift <= 1e-3 * bounding_box_diagonal(mesh.vertices)
    # Counted where the head layer does not reach: the horse poses bow the neck by more
    # than 90 degrees, which is motion, not folding.
    outside_head = layered["head_weights"] == 0
    assert (folded(result, outside_head)[:frames]
            <= folded(reference, outside_head)[:frames]).all()


def test_a_scribble_on_the_hump_runs_and_warns_naming_the_node(tmp_path):
    if not (GRAPHS.parent.parent / "shared" / "data").is_dir():
        pytest.skip("real data not found at ../shared/data")
    result = subprocess.run(
        [sys.executable, "-m", "animsynth.runtime.cli", "run", str(GRAPHS / "camel-layered.json"),
         "--set", f"legs_scribble.spheres={json.dumps(HUMP)}", "--report", str(tmp_path / "r.json"),
         "--cache", str(tmp_path / "cache"), "--set", "out.path=" + str(tmp_path / "o.npz"),
         "--set", "filmstrip.path=" + str(tmp_path / "f.png"),
         "--set", "legs_partition_picture.path=" + str(tmp_path / "p.png")],
        capture_output=True, text=True, timeout=1800)
    assert result.returncode == 0, result.stderr
    assert "warning: legs_selection: the scribble marks" in result.stderr
    records = {r["id"]: r for r in json.loads((tmp_path / "r.json").read_text())["nodes"]}
    assert any("selects none" in w for w in records["legs_selection"]["warnings"])
    assert any("weight is 0" in w for w in records["legs_weights"]["warnings"])
