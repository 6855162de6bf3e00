"""Blending weights between partitions (paper section 3.2.2, Eq. 5, and section 4).

The weight w_i of target face i says how much of the layer's deformation it
takes: 1 copies it, 0 keeps the base. Eq. 5 makes them smooth over the face
adjacency while softly holding constrained faces, with kappa = 10000:

    sum_i sum_{j in Q_i} |w_i - w_j|^2 + kappa sum_{a in Phi} |w_a - 1|^2
                                       + kappa sum_{b in Psi} |w_b|^2.

Each adjacent pair appears twice in the double sum, so the energy is
2 w^T L w + kappa sum_c |w_c - t_c|^2 with L the graph Laplacian of the face
adjacency, and its minimizer solves

    (2 L + kappa diag(c)) w = kappa diag(c) t,

c marking the constrained faces and t their targets (1 selected, 0 not).

- Partition mode (section 3.2.2): the constrained faces are the stiff ones,
  whichever are selected. The matrix depends on the partition only, so
  :class:`PartitionBlend` factors it once and each new selection costs one
  solve. A connected piece of the mesh without any stiff face would leave
  the system singular: its faces are held at 0 (they keep the base).
- Geodesic mode (section 4, Fig. 11; no stiff parts, e.g. faces): scribbled
  faces are held at 1, faces at least ``distance`` from the scribble are
  held at 0, and Eq. 5 fills the band in between. The distance is the true
  geodesic distance on the surface from the scribbled faces' vertices, by
  the heat method (Crane, Weischedel and Wardetzky 2013: one backward Euler
  heat step of time h^2 from the sources, its normalized gradient, a Poisson
  solve), computed by potpourri3d's ``MeshHeatMethodDistanceSolver`` on an
  intrinsic Delaunay triangulation, which copes with poor triangles; a face
  takes the mean of its corners' distances. Within a few percent of the
  exact geodesic (a shortest path over the face graph overestimated it by
  the graph's zigzag), and one sparse factorization.

Weights are clipped to [0, 1]; the soft constraints leave them off by about
1/kappa otherwise.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from animsynth.nodes.kernels.errors import InvalidInput
from animsynth.nodes.kernels.linalg import SPDSolver
from animsynth.nodes.kernels.mesh import bounding_box_diagonal, check_mesh, face_adjacency

KAPPA = 1e4

# Weights this close to 0 or 1 are the round-off of an exact 0 or 1.
SNAP = 1e-9


def face_graph_laplacian(faces: np.ndarray) -> sp.csr_matrix:
    """Graph Laplacian of the face adjacency (degree minus adjacency).

    Parameters
    ----------
    faces : (m, 3) int array

    Returns
    -------
    (m, m) scipy.sparse.csr_matrix of float64, symmetric, rows sum to 0.
    """
    pairs = face_adjacency(faces)
    m = len(faces)
    adjacency = sp.csr_matrix(
        (np.ones(2 * len(pairs)), (pairs.ravel(), pairs[:, ::-1].ravel())), shape=(m, m)
    )
    return (sp.diags(np.asarray(adjacency.sum(axis=1)).ravel()) - adjacency).tocsr()


def _held_anywhere(laplacian: sp.csr_matrix, held: np.ndarray) -> np.ndarray:
    """Faces whose connected piece of the mesh contains a held face."""
    n_pieces, piece = connected_components(laplacian, directed=False)
    return (np.bincount(piece[held], minlength=n_pieces) > 0)[piece]


def smooth_weights_matrix(laplacian: sp.csr_matrix, held: np.ndarray, kappa: float) -> sp.csc_matrix:
    """System matrix 2 L + kappa diag(held) of Eq. 5.

    Parameters
    ----------
    laplacian : (m, m) sparse face graph Laplacian
    held : (m,) bool array, faces with a soft constraint; every connected piece
        of the mesh must have one
    kappa : float

    Returns
    -------
    (m, m) scipy.sparse.csc_matrix, symmetric positive definite
    """
    return (2.0 * laplacian + sp.diags(kappa * held.astype(np.float64))).tocsc()


class PartitionBlend:
    """Eq. 5 in partition mode, factored once per partition.

    Parameters
    ----------
    faces : (m, 3) int array
    parts : (m,) int array, stiff part per face, -1 flexible (``partition.stiff_parts``)
    kappa : float, the soft-constraint weight of Eq. 5
    """

    def __init__(self, faces: np.ndarray, parts: np.ndarray, kappa: float = KAPPA) -> None:
        parts = np.asarray(parts)
        if parts.shape != (len(faces),):
            raise InvalidInput(f"partition has shape {parts.shape}, expected ({len(faces)},)")
        if not kappa > 0:
            raise InvalidInput(f"kappa {kappa} must be positive")
        laplacian = face_graph_laplacian(faces)
        self.stiff = parts >= 0
        # Pieces without a stiff face are held at 0 so that the system stays definite.
        self.held = self.stiff | ~_held_anywhere(laplacian, self.stiff)
        self.kappa = float(kappa)
        self._solver = SPDSolver(smooth_weights_matrix(laplacian, self.held, self.kappa))

    def weights(self, selected: np.ndarray) -> np.ndarray:
        """Blending weight of every face for one selection.

        Parameters
        ----------
        selected : (m,) bool array, selected faces (``scribble.selected_faces``);
            only stiff ones count

        Returns
        -------
        (m,) float64 array in [0, 1]: 1 on selected stiff faces, 0 on the other
        stiff faces, smooth across flexible faces.
        """
        selected = np.asarray(selected, dtype=bool)
        if selected.shape != self.stiff.shape:
            raise InvalidInput(
                f"selection has shape {selected.shape}, the partition {self.stiff.shape}"
            )
        target = (selected & self.stiff).astype(np.float64)
        return held_exactly(self._solver.solve(self.kappa * target), self.held, target)


def scribble_distance(vertices: np.ndarray, faces: np.ndarray, scribbled: np.ndarray) -> np.ndarray:
    """Geodesic distance of every face from the scribbled faces, by the heat method.

    The sources are the scribbled faces' vertices; every face gets the mean
    of its three corners' distances, so scribbled faces are at 0 and their
    neighbours at about a third of a face width. The mesh is solved in units
    of its bounding-box diagonal (so that a mesh in millimetres gives the same
    answer as in metres) and the result scaled back. Faces on pieces of the
    mesh (face adjacency) without a scribbled face are at Inf.

    Parameters
    ----------
    vertices : (n, 3) float array
    faces : (m, 3) int array
    scribbled : (m,) bool array, at least one True

    Returns
    -------
    (m,) float64 array, in the mesh's units
    """
    scribbled = np.asarray(scribbled, dtype=bool)
    if not scribbled.any():
        raise InvalidInput("geodesic blending needs a scribble with at least one face")
    faces = np.asarray(faces, dtype=np.int64)
    used, compact = np.unique(faces, return_inverse=True)
    compact = compact.reshape(faces.shape)
    diagonal = bounding_box_diagonal(vertices) or 1.0
    points = (np.asarray(vertices, dtype=np.float64)[used] - vertices[used].min(axis=0)) / diagonal
    sources = np.unique(compact[scribbled])
    distance = heat_method_distance(points, compact, sources)[compact].mean(axis=1) * diagonal
    reached = _held_anywhere(face_graph_laplacian(faces), scribbled)
    return np.where(reached & np.isfinite(distance), distance, np.inf)


def heat_distance_solver(vertices: np.ndarray, faces: np.ndarray):
    """potpourri3d's heat-method solver of a mesh, its operators factored once for any
    sources (a solve then costs a fifteenth of a new solver at Elephant size).

    On an intrinsic Delaunay triangulation of the mesh (robust to thin and
    degenerate triangles); on a mesh it cannot build that triangulation of,
    on the mesh as it is.

    Parameters
    ----------
    vertices : (n, 3) float array, every vertex used by a face
    faces : (m, 3) int array

    Returns
    -------
    potpourri3d.MeshHeatMethodDistanceSolver
    """
    try:
        import potpourri3d
    except ImportError:
        raise InvalidInput("geodesic distances need the package potpourri3d "
                           "(pip install potpourri3d)") from None
    try:
        return potpourri3d.MeshHeatMethodDistanceSolver(vertices, faces, use_robust=True)
    except (RuntimeError, ValueError):
        return potpourri3d.MeshHeatMethodDistanceSolver(vertices, faces, use_robust=False)


def heat_method_distance(vertices: np.ndarray, faces: np.ndarray, sources: np.ndarray,
                         solver=None) -> np.ndarray:
    """Geodesic distance of every vertex from the nearest source vertex (heat method).

    Parameters
    ----------
    vertices : (n, 3) float array, every vertex used by a face
    faces : (m, 3) int array
    sources : (s,) int array of vertex ids, at least one
    solver : :func:`heat_distance_solver` of this mesh, optional (made here without)

    Returns
    -------
    (n,) float64 array, 0 at the sources, in the vertices' units
    """
    solver = heat_distance_solver(vertices, faces) if solver is None else solver
    distance = np.asarray(solver.compute_distance_multisource(np.asarray(sources).tolist()),
                          dtype=np.float64)
    # The Poisson solve fixes distance only up to a constant, and inside a large source
    # set the smoothed values dip below the rim's. The sources are at 0 by definition,
    # and nothing is nearer.
    distance[sources] = 0.0
    return np.maximum(distance, 0.0)


def geodesic_weights(
    vertices: np.ndarray,
    faces: np.ndarray,
    scribbled: np.ndarray,
    distance: float,
    kappa: float = KAPPA,
) -> np.ndarray:
    """Blending weights falling off over ``distance`` from a scribble (section 4).

    Parameters
    ----------
    vertices : (n, 3) float array
    faces : (m, 3) int array
    scribbled : (m,) bool array, the faces that take the layer fully
    distance : float, width of the falloff band, relative to the bounding-box diagonal
    kappa : float, the soft-constraint weight of Eq. 5

    Returns
    -------
    (m,) float64 array in [0, 1]: 1 on scribbled faces, 0 from the band's end on (and
    on pieces of the mesh the scribble does not reach), Eq. 5 in the band.
    """
    check_mesh(vertices, faces)
    scribbled = np.asarray(scribbled, dtype=bool)
    if scribbled.shape != (len(faces),):
        raise InvalidInput(f"scribble has shape {scribbled.shape}, expected ({len(faces)},)")
    if not (np.isfinite(distance) and distance >= 0):
        raise InvalidInput(f"falloff distance {distance} must be a non-negative number")
    reach = scribble_distance(vertices, faces, scribbled)
    # At least the band's width away (not more than it: a band of width 0 is a hard cut).
    far = ~scribbled & (reach >= distance * bounding_box_diagonal(vertices))
    held = scribbled | far
    matrix = smooth_weights_matrix(face_graph_laplacian(faces), held, kappa)
    target = scribbled.astype(np.float64)
    return held_exactly(SPDSolver(matrix).solve(kappa * target), held, target)


def held_exactly(weights: np.ndarray, held: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Solved weights with held faces at exactly their target and the rest in [0, 1].

    The soft constraints of Eq. 5 leave held faces within about 1/kappa of their
    targets; the paper's weights are exactly 1 and 0 there, and faces of weight
    exactly 0 or 1 are the ones blending can copy instead of interpolate.

    Parameters
    ----------
    weights : (m,) float array, the solution of Eq. 5
    held : (m,) bool array, softly constrained faces
    target : (m,) float array, their targets (0 or 1)

    Returns
    -------
    (m,) float64 array in [0, 1]; values within ``SNAP`` of 0 or 1 made exact.
    """
    weights = np.where(held, target, np.clip(weights, 0.0, 1.0))
    weights[weights < SNAP] = 0.0
    weights[weights > 1.0 - SNAP] = 1.0
    return weights
