"""Self-transfer through ``graphs/horse-camel.json`` with a target stored at lower precision (slow).

An animation transferred onto its own rest pose with identity markers must come
back (SPEC 3, transfer), also when the target mesh went through a file that
keeps fewer digits than the source: 9 significant digits (what many OBJ
exporters write) or float32 (PLY, glTF). The two meshes then differ by
round-off, and the correspondence (section 3.1.3) must still map each face to
itself instead of averaging its neighbours: a uniform average of up to 64
faces used to give errors of 1.8% of the diagonal here.

The source is Sumner's horse gallop moved by a rotation and a translation in
float64, so that its coordinates are not float32 values and rounding the target
to float32 really changes it. The transfer pins its anchors at rest, so each
frame is compared after removing its mean translation.
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

import numpy as np
import pytest

import animsynth.nodes.steps  # noqa: F401  (registers the node types)
from animsynth.graph import load_graph
from animsynth.nodes.formats import write_mesh
from animsynth.nodes.kernels.mesh import Mesh, bounding_box_diagonal
from animsynth.runtime import Session

ROOT = Path(__file__).resolve().parents[1]
GALLOP = ROOT.parent / "shared" / "data" / "gallop" / "horse-gallop.npz"
MARKERS = ROOT.parent / "shared" / "data" / "horse-camel" / "markers-horse-camel-107.txt"
GRAPH = ROOT / "graphs" / "horse-camel.json"

pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(not GALLOP.is_file(), reason=f"horse gallop not found at {GALLOP}"),
]

# Every 4th frame of the 48: the whole stride, a quarter of the solve.
FRAMES = slice(0, 48, 4)


@lru_cache(maxsize=1)
def _moved_gallop() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The gallop rotated 0.7 rad about (1, 2, 3) and shifted, in float64.

    Returns
    -------
    reference : (n, 3) float64, faces : (m, 3) int64, frames : (k, n, 3) float64
    """
    data = np.load(GALLOP)
    axis = np.array([1.0, 2.0, 3.0]) / np.sqrt(14.0)
    cross = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    rotation = np.eye(3) + np.sin(0.7) * cross + (1 - np.cos(0.7)) * cross @ cross
    shift = np.array([0.31, -1.7, 2.9])

    def moved(points):
        return points.astype(np.float64) @ rotation.T + shift

    return moved(data["reference"]), data["faces"].astype(np.int64), moved(data["frames"][FRAMES])


def _self_transfer(folder: Path, target_file: str) -> tuple[np.ndarray, np.ndarray]:
    """Frames of the moved gallop transferred onto its own rest pose, read from
    ``target_file`` (a name in ``folder`` whose extension picks the precision).

    Returns
    -------
    result, expected : (k, n, 3) float64 arrays, each frame's mean translation removed
    """
    reference, faces, frames = _moved_gallop()
    np.savez(folder / "gallop.npz", reference=reference, faces=faces, frames=frames)
    write_mesh(folder / target_file, Mesh(reference, faces))
    # Identity markers on the 107 horse vertices the horse -> camel set uses: well
    # spread, and where a user would put them.
    horse = np.loadtxt(MARKERS, dtype=np.int64)[:, 0]
    np.savetxt(folder / "identity.txt", np.stack([horse, horse], axis=1), fmt="%d")
    session = Session(load_graph(GRAPH), cache_dir=False)
    session.set("source", "path", str(folder / "gallop.npz"))
    session.set("target", "path", str(folder / target_file))
    session.set("markers", "path", str(folder / "identity.txt"))
    run = session.run(targets=["transfer", "correspondence", "warp"])
    for node in ("warp", "correspondence", "transfer"):
        assert not run.states[node].warnings, (node, run.states[node].warnings)
    result = run["transfer"].frames
    return (result - result.mean(axis=1, keepdims=True),
            frames - frames.mean(axis=1, keepdims=True))


@pytest.mark.parametrize(("target_file", "tolerance"), [
    ("target.obj", 1e-6),  # write_obj: 9 significant digits
    ("target.ply", 1e-5),  # binary PLY: float32
])
def test_self_transfer_survives_a_target_stored_at_lower_precision(tmp_path, target_file, tolerance):
    result, expected = _self_transfer(tmp_path, target_file)
    diagonal = bounding_box_diagonal(expected[0])
    error = np.linalg.norm(result - expected, axis=-1).max() / diagonal
    print(f"{target_file}: max error {error:.2e} of the diagonal")
    assert error <= tolerance
    # The test means something only if the target file did change the mesh.
    stored = Session(load_graph(GRAPH), cache_dir=False)
    stored.set("target", "path", str(tmp_path / target_file))
    rest = stored.run(targets=["target"])["target"].vertices
    assert np.abs(rest - _moved_gallop()[0]).max() > 1e-12 * diagonal
