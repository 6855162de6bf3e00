"""Horse -> camel plain deformation transfer against Sumner & Popovic's camels (slow).

Pipeline: the graph file ``graphs/horse-camel.json`` as users run it: warp
(section 3.1.2, refined by the closest-point fit unless ``refine`` is off),
correspondence (3.1.3, kernel-weighted), source gradients averaged onto the camel, everything selected (no
blending), Eq. 6 solved by ``transfer``. Each result
is compared with the published camel pose after removing both meshes' mean
translation (the anchor fixes an arbitrary absolute position).

Reference points: two public re-implementations of Sumner's method score a
mean RMS vertex error of 1.82% and 1.83% of the camel's bounding-box
diagonal; the better one folds 41 faces a pose on average (normal more than
90 degrees from the same face of Sumner's camel).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache, lru_cache
from pathlib import Path

import numpy as np
import pytest

import animsynth.nodes.steps  # noqa: F401  (registers the node types)
from animsynth.graph import load_graph
from animsynth.nodes.formats.obj import read_obj
from animsynth.nodes.kernels import linalg
from animsynth.nodes.kernels.mesh import bounding_box_diagonal, face_normals
from animsynth.runtime import Session

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "horse-camel"
POSES = range(1, 11)

pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(
        not DATA.is_dir(), reason=f"horse-camel data not found at {DATA} (../shared/data)"
    ),
]


@dataclass(frozen=True)
class Score:
    """Per-pose RMS error (% of the camel diagonal) and fold counts."""

    errors: np.ndarray
    folds: np.ndarray


GRAPH = Path(__file__).resolve().parents[1] / "graphs" / "horse-camel.json"


@lru_cache(maxsize=1)
def _camels():
    camel = read_obj(DATA / "camel" / "camel-reference.obj")
    camel_poses = np.stack([read_obj(DATA / "camel" / f"camel-{i:02d}.obj").vertices for i in POSES])
    return camel, camel_poses


@lru_cache(maxsize=1)
def _session() -> Session:
    """One session for every variant, so the loads and the camel's factorization are shared."""
    return Session(load_graph(GRAPH), cache_dir=False)


def transfer_horse_to_camel(n_markers: int, refine: bool) -> np.ndarray:
    """Camel poses from horse-01..10 by ``graphs/horse-camel.json``, everything selected.

    Returns
    -------
    (10, n_camel, 3) float64 array
    """
    session = _session()
    session.set("markers", "path", str(DATA / f"markers-horse-camel-{n_markers}.txt"))
    session.set("warp", "refine", refine)
    return session.run(targets=["transfer"])["transfer"].frames


def score(result: np.ndarray) -> Score:
    """Errors and folds of transferred camel poses against Sumner's."""
    camel, camel_poses = _camels()
    centred = result - result.mean(axis=1, keepdims=True)
    expected = camel_poses - camel_poses.mean(axis=1, keepdims=True)
    rms = np.sqrt(np.mean(np.sum((centred - expected) ** 2, axis=-1), axis=1))
    errors = 100 * rms / bounding_box_diagonal(camel.vertices)
    folds = np.array([
        int((np.sum(face_normals(r, camel.faces) * face_normals(e, camel.faces), axis=1) < 0).sum())
        for r, e in zip(result, camel_poses)
    ])
    return Score(errors, folds)


@cache
def _scored(n_markers: int, refine: bool) -> tuple[Score, bool]:
    result = transfer_horse_to_camel(n_markers, refine)
    return score(result), bool(np.isfinite(result).all())


def _report(label: str, s: Score) -> None:
    print(f"{label}: mean {s.errors.mean():.3f}% per pose {np.round(s.errors, 2).tolist()} "
          f"folds mean {s.folds.mean():.1f}")


@pytest.mark.parametrize("refine", [False, True])
def test_107_markers_beat_public_reimplementations(refine):
    s, finite = _scored(107, refine)
    _report(f"107 markers, refine={refine}", s)
    assert finite, "an output vertex is NaN or Inf"
    assert s.errors.mean() < 1.82


def test_107_markers_with_the_graphs_defaults_reach_target_accuracy():
    # graphs/horse-camel.json as it is (refined warp, kernel-weighted correspondence):
    # 1.429% and 19.9 folded faces a pose when written; 1.462% and 21.3 before.
    s, _ = _scored(107, True)
    assert s.errors.mean() < 1.445
    assert s.folds.mean() < 20.5


def test_17_markers_refined_reach_target_accuracy():
    # 1.723% and 25.9 folds when written; 1.789% and 27.3 before.
    s, finite = _scored(17, True)
    _report("17 markers, refine=True", s)
    assert finite
    assert s.errors.mean() < 1.745
    assert s.folds.mean() < 27


def test_17_markers_plain_warp_is_improved_by_refinement():
    plain, finite = _scored(17, False)
    _report("17 markers, refine=False", plain)
    refined, _ = _scored(17, True)
    assert finite
    # The paper's warp alone collapses these meshes to sheets and threads (2.4%);
    # the fit must help by far.
    assert plain.errors.mean() < 2.5
    assert refined.errors.mean() < plain.errors.mean() - 0.5


@pytest.mark.skipif(linalg.pardiso_solver_class() is None, reason="MKL PARDISO not installed")
def test_pardiso_gives_the_superlu_result_to_1e9(monkeypatch):
    # Horse and camel are below PARDISO_FROM, so the graph solves them by SuperLU;
    # the million size uses PARDISO. Both must give the same camels.
    by_superlu = transfer_horse_to_camel(107, True)
    factored = []

    class CountedPardiso(linalg._PardisoCholesky):
        def factor(self, matrix):
            super().factor(matrix)
            factored.append(matrix.shape[0])

    monkeypatch.setattr(linalg, "PARDISO_FROM", 0)
    monkeypatch.setattr(linalg, "_PardisoCholesky", CountedPardiso)
    session = Session(load_graph(GRAPH), cache_dir=False)
    session.set("markers", "path", str(DATA / "markers-horse-camel-107.txt"))
    by_pardiso = session.run(targets=["transfer"])["transfer"].frames
    assert factored, "no system went to PARDISO"
    camel, _ = _camels()
    difference = np.abs(by_pardiso - by_superlu).max() / bounding_box_diagonal(camel.vertices)
    print(f"PARDISO systems {factored}; largest difference {difference:.2e} of the camel's size")
    assert difference < 1e-9
    assert np.abs(score(by_pardiso).errors - score(by_superlu).errors).max() < 1e-9
