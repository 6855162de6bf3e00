"""Triangle meshes and animations as plain data, with the topology kernels
every algorithm step shares.

A :class:`Mesh` is two arrays, an :class:`Animation` is a reference mesh plus
``k`` frames of vertex positions over its connectivity. Both are frozen
dataclasses of numpy arrays, so the engine can hash and store them like any
other value; nothing here imports the engine.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from animsynth.nodes.kernels.errors import InvalidInput


@dataclass(frozen=True, eq=False)
class Mesh:
    """A triangle mesh.

    Attributes
    ----------
    vertices : (n, 3) float64 array
    faces : (m, 3) int64 array, 0-based, counter-clockwise seen from outside
    """

    vertices: np.ndarray
    faces: np.ndarray

    def __post_init__(self) -> None:
        object.__setattr__(self, "vertices", np.ascontiguousarray(self.vertices, dtype=np.float64))
        object.__setattr__(self, "faces", np.ascontiguousarray(self.faces, dtype=np.int64))

    @property
    def n_vertices(self) -> int:
        return int(self.vertices.shape[0])

    @property
    def n_faces(self) -> int:
        return int(self.faces.shape[0])


@dataclass(frozen=True, eq=False)
class Animation:
    """A mesh animation: ``k`` frames of vertex positions over one connectivity.

    Attributes
    ----------
    reference : Mesh, the rest pose the frames deform
    frames : (k, n, 3) float64 array
    fps : float, frames per second for playback
    """

    reference: Mesh
    frames: np.ndarray
    fps: float = 24.0

    def __post_init__(self) -> None:
        frames = np.ascontiguousarray(self.frames, dtype=np.float64)
        if frames.ndim != 3 or frames.shape[1:] != self.reference.vertices.shape:
            raise InvalidInput(
                f"animation frames have shape {frames.shape}, expected "
                f"(k, {self.reference.n_vertices}, 3) to match the reference mesh"
            )
        object.__setattr__(self, "frames", frames)
        object.__setattr__(self, "fps", float(self.fps))

    @property
    def n_frames(self) -> int:
        return int(self.frames.shape[0])


def bounding_box_diagonal(vertices: np.ndarray) -> float:
    """Length of the diagonal of the axis-aligned bounding box.

    Parameters
    ----------
    vertices : (n, 3) float array

    Returns
    -------
    float, 0.0 for an empty array.
    """
    if len(vertices) == 0:
        return 0.0
    return float(np.linalg.norm(vertices.max(axis=0) - vertices.min(axis=0)))


def face_cross_products(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Unnormalized normal (e1 x e2) of every face; its norm is twice the area.

    Parameters
    ----------
    vertices : (..., n, 3) float array, one or several frames
    faces : (m, 3) int array

    Returns
    -------
    (..., m, 3) float array
    """
    v0 = vertices[..., faces[:, 0], :]
    return np.cross(vertices[..., faces[:, 1], :] - v0, vertices[..., faces[:, 2], :] - v0)


def face_areas(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Area of every face.

    Parameters
    ----------
    vertices : (n, 3) float array
    faces : (m, 3) int array

    Returns
    -------
    (m,) float array
    """
    return 0.5 * np.linalg.norm(face_cross_products(vertices, faces), axis=-1)


def face_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Unit normal of every face.

    Parameters
    ----------
    vertices : (n, 3) float array
    faces : (m, 3) int array, counter-clockwise

    Returns
    -------
    (m, 3) float array; zero rows for degenerate faces.
    """
    cross = face_cross_products(vertices, faces)
    norm = np.linalg.norm(cross, axis=-1, keepdims=True)
    return np.divide(cross, norm, out=np.zeros_like(cross), where=norm > 0)


def vertex_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Unit area-weighted normal of every vertex.

    Parameters
    ----------
    vertices : (n, 3) float array
    faces : (m, 3) int array, counter-clockwise

    Returns
    -------
    (n, 3) float array; zero rows for vertices no face with area uses.
    """
    cross = face_cross_products(vertices, faces)
    corners = faces.ravel()
    summed = np.stack(
        [np.bincount(corners, weights=np.repeat(cross[:, c], 3), minlength=len(vertices)) for c in range(3)],
        axis=1,
    )
    norm = np.linalg.norm(summed, axis=1, keepdims=True)
    return np.divide(summed, norm, out=np.zeros_like(summed), where=norm > 0)


def face_centroids(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Centroid of every face.

    Parameters
    ----------
    vertices : (n, 3) float array
    faces : (m, 3) int array

    Returns
    -------
    (m, 3) float array
    """
    # The same sums as vertices[faces].mean(axis=1), bit for bit, 3x faster: a reduction
    # over an axis of length 3 costs more than the two additions.
    return (vertices[faces[:, 0]] + vertices[faces[:, 1]] + vertices[faces[:, 2]]) / 3


def point_tree(points: np.ndarray) -> cKDTree:
    """A KD-tree over points on a surface, for nearest-point queries from anywhere.

    Built with sliding-midpoint splits and uncompacted cells
    (``balanced_tree=False, compact_nodes=False``): queries from points far
    off the surface, such as the faces of a monster's wing that a
    quadruped has no counterpart for, ran 13 times faster so (22k such
    queries against 1M centroids: 0.66 s instead of 8.5 s), and the tree
    builds faster; results are the same, exact nearest neighbours.

    Parameters
    ----------
    points : (n, 3) float array

    Returns
    -------
    scipy.spatial.cKDTree
    """
    return cKDTree(points, balanced_tree=False, compact_nodes=False)


def half_edges(faces: np.ndarray) -> np.ndarray:
    """The three directed edges of every face, in face order.

    Parameters
    ----------
    faces : (m, 3) int array

    Returns
    -------
    (3 m, 2) int array; rows 3f, 3f+1, 3f+2 are (v0, v1), (v1, v2), (v2, v0) of face f.
    """
    return np.stack([faces, np.roll(faces, -1, axis=1)], axis=-1).reshape(-1, 2)


def edge_face_incidence(faces: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Undirected edges and how many faces use each.

    Parameters
    ----------
    faces : (m, 3) int array

    Returns
    -------
    edges : (e, 2) int array, sorted vertex pairs, unique
    edge_of_half_edge : (3 m,) int array, the edge index of each row of :func:`half_edges`
    counts : (e,) int array, faces per edge (1 boundary, 2 manifold, more non-manifold)
    """
    directed = np.sort(half_edges(faces), axis=1)
    # One int64 key per edge: a 1-D unique is several times faster than unique rows.
    base = int(faces.max(initial=0)) + 1
    keys, inverse, counts = np.unique(directed[:, 0] * base + directed[:, 1],
                                      return_inverse=True, return_counts=True)
    edges = np.stack([keys // base, keys % base], axis=1)
    return edges, inverse.reshape(-1), counts


def face_adjacency(faces: np.ndarray) -> np.ndarray:
    """Pairs of faces that share an edge.

    On a non-manifold edge every pair of its faces is adjacent.

    Parameters
    ----------
    faces : (m, 3) int array

    Returns
    -------
    (p, 2) int array, each unordered pair once with the smaller face first.
    """
    _, edge_of, _ = edge_face_incidence(faces)
    face_of = np.repeat(np.arange(len(faces)), 3)
    order = np.argsort(edge_of, kind="stable")
    edge_sorted, face_sorted = edge_of[order], face_of[order]
    # Faces around one edge are contiguous after sorting; pair each with the ones after it.
    pairs = []
    offset = 1
    while True:
        same = edge_sorted[offset:] == edge_sorted[:-offset] if offset < len(edge_sorted) else None
        if same is None or not same.any():
            break
        pairs.append(np.stack([face_sorted[:-offset][same], face_sorted[offset:][same]], axis=1))
        offset += 1
    if not pairs:
        return np.zeros((0, 2), dtype=np.int64)
    pairs = np.sort(np.concatenate(pairs), axis=1)
    # Two faces sharing two edges are one pair.
    keys = np.unique(pairs[:, 0] * len(faces) + pairs[:, 1])
    return np.stack([keys // len(faces), keys % len(faces)], axis=1)


def face_adjacency_matrix(faces: np.ndarray) -> sp.csr_matrix:
    """Symmetric 0/1 matrix of faces sharing an edge.

    Parameters
    ----------
    faces : (m, 3) int array

    Returns
    -------
    (m, m) scipy.sparse.csr_matrix of float64
    """
    pairs = face_adjacency(faces)
    m = len(faces)
    rows = np.concatenate([pairs[:, 0], pairs[:, 1]])
    cols = np.concatenate([pairs[:, 1], pairs[:, 0]])
    return sp.csr_matrix((np.ones(len(rows)), (rows, cols)), shape=(m, m))


def check_mesh(vertices: np.ndarray, faces: np.ndarray, name: str = "mesh") -> None:
    """Reject meshes no algorithm step can use, with a message naming what is wrong.

    Degenerate faces, unreferenced vertices and non-manifold edges are allowed
    (the kernels handle them); what is rejected cannot mean anything.

    Parameters
    ----------
    vertices : (n, 3) float array
    faces : (m, 3) int array
    name : str, how to call the mesh in the message

    Raises
    ------
    InvalidInput
        wrong shapes, non-finite or overflowing coordinates (beyond
        :data:`MAX_COORDINATE`), face indices out of range, no faces.
    """
    if vertices.ndim != 2 or vertices.shape[1] != 3:
        raise InvalidInput(f"{name}: vertices have shape {vertices.shape}, expected (n, 3)")
    if faces.ndim != 2 or faces.shape[1] != 3:
        raise InvalidInput(f"{name}: faces have shape {faces.shape}, expected (m, 3)")
    if len(faces) == 0:
        raise InvalidInput(f"{name}: has no faces")
    bad = ~np.isfinite(vertices).all(axis=1)
    if bad.any():
        raise InvalidInput(
            f"{name}: {int(bad.sum())} vertices have NaN or Inf coordinates "
            f"(first: vertex {int(np.flatnonzero(bad)[0])})"
        )
    if faces.min() < 0 or faces.max() >= len(vertices):
        worst = int(faces.max()) if faces.max() >= len(vertices) else int(faces.min())
        raise InvalidInput(
            f"{name}: face index {worst} out of range for {len(vertices)} vertices"
        )
    extent = float(np.abs(vertices).max(initial=0.0))
    if extent > MAX_COORDINATE:
        raise InvalidInput(
            f"{name}: coordinates reach {extent:.3g}; beyond {MAX_COORDINATE:g} the products "
            "of geometry (areas, normals, least squares) overflow double precision: rescale "
            "the mesh (e.g. with a transform node)")


# Squares of squares of coordinates appear in the solves (normal equations of areas); past
# 1e75 they overflow float64's 1.8e308. No real mesh comes near it.
MAX_COORDINATE = 1e75


def vertex_components(n_vertices: int, faces: np.ndarray) -> tuple[int, np.ndarray]:
    """Connected components of the vertices that ``faces`` use.

    Parameters
    ----------
    n_vertices : int
    faces : (m, 3) int array

    Returns
    -------
    count : int, number of components among used vertices
    labels : (n,) int array, component of each vertex, -1 for vertices no face uses
    """
    edges = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]]])
    adjacency = sp.csr_matrix(
        (np.ones(len(edges)), (edges[:, 0], edges[:, 1])), shape=(n_vertices, n_vertices)
    )
    _, all_labels = connected_components(adjacency, directed=False)
    used = np.zeros(n_vertices, dtype=bool)
    used[faces.ravel()] = True
    components, used_labels = np.unique(all_labels[used], return_inverse=True)
    labels = np.full(n_vertices, -1, dtype=np.int64)
    labels[used] = used_labels.reshape(-1)
    return len(components), labels
