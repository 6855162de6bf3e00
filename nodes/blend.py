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
  faces are held at 1, faces farther than ``distance`` from the scribble are
  held at 0, and Eq. 5 fills the band in between. The distance is the
  shortest path over the face adjacency graph with edges weighted by
  centroid distance (Dijkstra, ``scipy.sparse.csgraph``), from the scribbled
  faces outward. It overestimates the true geodesic by the zigzag of the
  face graph (a few percent on regular meshes), which is harmless for a
  user-chosen falloff width, and costs one multi-source Dijkstra.

Weights are clipped to [0, 1]; the soft constraints leave them off by about
1/kappa otherwise.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components, dijkstra

from animsynth.graph import In, Node, Out, Param, register, types
from animsynth.nodes.errors import InvalidInput
from animsynth.nodes.mesh import (
    SPDSolver,
    bounding_box_diagonal,
    check_mesh,
    face_adjacency,
    face_centroids,
)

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

    Attributes
    ----------
    factorizations : int, how many times the system matrix was factored (1)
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
        self.factorizations = 1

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
    """Approximate geodesic distance of every face from the scribbled faces.

    Shortest paths over the face adjacency graph, edges weighted by the
    distance between the two centroids; 0 on scribbled faces, Inf where no
    path leads.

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
    centroids = face_centroids(vertices, faces)
    pairs = face_adjacency(faces)
    m = len(faces)
    # A zero-length edge would be read as "no edge" by csgraph; keep it a tiny positive.
    length = np.linalg.norm(centroids[pairs[:, 0]] - centroids[pairs[:, 1]], axis=1)
    length = np.maximum(length, np.finfo(float).tiny)
    graph = sp.csr_matrix((length, (pairs[:, 0], pairs[:, 1])), shape=(m, m))
    return dijkstra(graph, directed=False, indices=np.flatnonzero(scribbled), min_only=True)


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
    (m,) float64 array in [0, 1]: 1 on scribbled faces, 0 beyond the band (and
    on pieces of the mesh the scribble does not reach), Eq. 5 in the band.
    """
    check_mesh(vertices, faces)
    scribbled = np.asarray(scribbled, dtype=bool)
    if scribbled.shape != (len(faces),):
        raise InvalidInput(f"scribble has shape {scribbled.shape}, expected ({len(faces)},)")
    if not (np.isfinite(distance) and distance >= 0):
        raise InvalidInput(f"falloff distance {distance} must be a non-negative number")
    reach = scribble_distance(vertices, faces, scribbled)
    far = reach > distance * bounding_box_diagonal(vertices)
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


@register
class BlendSystem(Node):
    """Eq. 5's system for one partition, factored once and reused by every selection."""

    type_id = "blend_system"
    inputs = {"mesh": In(types.Mesh, doc="the target"), "partition": In(types.Partition)}
    outputs = {"system": Out(types.Solver, memory_only=True, doc="the factored Eq. 5")}
    params = {"kappa": Param("float", KAPPA, range=(1e-6, 1e12), doc="kappa of Eq. 5")}

    def compute(self, ctx, mesh, partition, kappa):
        return PartitionBlend(mesh.faces, partition.parts, kappa)


@register
class BlendWeights(Node):
    """Blending weights (3.2.2, Eq. 5): 1 on selected stiff faces, 0 on other stiff faces."""

    type_id = "blend_weights"
    inputs = {"system": In(types.Solver, doc="from blend_system"),
              "selection": In(types.Selection, doc="from select")}
    outputs = {"weights": Out(types.Weights, doc="(m,) in [0, 1], smooth across flexible faces")}

    def compute(self, ctx, system, selection):
        weights = system.weights(selection)
        if not weights.any():
            ctx.warn("every blending weight is 0: this layer will not change the animation")
        elif (weights == 1).all():
            ctx.warn("every blending weight is 1: this layer replaces the whole base")
        return weights


@register
class GeodesicWeights(Node):
    """Weights falling from 1 to 0 over a distance from a scribble (paper section 4, faces)."""

    type_id = "geodesic_weights"
    inputs = {"mesh": In(types.Mesh), "scribble": In(types.Scribble)}
    outputs = {"weights": Out(types.Weights, doc="(m,) in [0, 1]")}
    params = {
        "distance": Param("float", 0.1, range=(0.0, 10.0),
                          doc="width of the falloff, as a fraction of the bounding-box diagonal"),
        "kappa": Param("float", KAPPA, range=(1e-6, 1e12), doc="kappa of Eq. 5"),
    }

    def compute(self, ctx, mesh, scribble, distance, kappa):
        return geodesic_weights(mesh.vertices, mesh.faces, scribble, distance, kappa)
