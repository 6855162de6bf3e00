"""Correspondence map between warped source and target faces (paper section 3.1.3).

Once :mod:`animsynth.nodes.warp` has brought both meshes into similar
shapes, a source face is compatible with a target face when their centroids
are close (within ``radius`` times the bounding-box diagonal of the warped
target) and their normals are less than 90 degrees apart (so the two sides of
an armpit do not match). A target face whose centroid coincides with a
compatible source face's (as every face does when a mesh is matched to
itself) takes that face alone. Every target face gets at least one source face: if
none is compatible, the nearest source face whose normal passes the test
(among the few nearest centroids), else simply the nearest.

The map is a sparse averaging operator A (m_target x m_source, rows sum to 1,
uniform weights over the compatible faces), built once with a KD-tree. A
target face's source deformation gradient is the row average A D of the
compatible faces' gradients. The average is of the matrices D themselves,
not of their rotations: the faces of one row lie within a few percent of the
diagonal of each other and turn nearly alike, so the mean is close to a
rotation times a stretch, and the least-squares transfer that follows
(Sumner & Popovic) fits vertices to these gradients without needing them to
be exact rotations. Interpolating rotations properly is the blend step's job.

Each target face averages at most ``max_neighbours`` source faces, the
nearest ones: on horse -> camel (2% radius, ~210 compatible faces a row
without the cap) 64 nearest give the same transfer error to 0.01% of the
diagonal, at a third of the cost.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.spatial import cKDTree

from animsynth.graph import In, Node, Out, Param, register, types
from animsynth.nodes.errors import InvalidInput
from animsynth.nodes.gradients import PolarGradients
from animsynth.nodes.mesh import (
    bounding_box_diagonal,
    check_memory,
    check_mesh,
    face_centroids,
    face_normals,
    point_tree,
)
from animsynth.nodes.rotations import polar_rotations

RADIUS = 0.02
MAX_NEIGHBOURS = 64

# Target faces matched at a time: bounds the (faces x neighbours) temporaries to a
# few hundred megabytes at any mesh size.
CHUNK = 1 << 16

# Centroid distance, relative to the diagonal, below which two faces are the same face.
EXACT_MATCH = 1e-9

# When no face is within the radius: how many nearest centroids to search for one
# that passes the normal test before settling for the nearest.
FALLBACK_CANDIDATES = 16


def compatible_faces(
    source_warped: np.ndarray,
    source_faces: np.ndarray,
    target_warped: np.ndarray,
    target_faces: np.ndarray,
    radius: float = RADIUS,
    max_neighbours: int = MAX_NEIGHBOURS,
) -> sp.csr_matrix:
    """Averaging operator from source faces to target faces (section 3.1.3).

    Parameters
    ----------
    source_warped : (n_s, 3) float array, the warped source vertices
    source_faces : (m_s, 3) int array
    target_warped : (n_t, 3) float array, the warped target vertices
    target_faces : (m_t, 3) int array
    radius : float, centroid distance, relative to the warped target's
        bounding-box diagonal
    max_neighbours : int, at most this many (nearest) compatible faces a row

    Returns
    -------
    (m_t, m_s) scipy.sparse.csr_matrix of float64; each row holds 1/c at its
    c >= 1 compatible source faces.
    """
    check_mesh(source_warped, source_faces, "warped source")
    check_mesh(target_warped, target_faces, "warped target")
    if not (np.isfinite(radius) and radius >= 0):
        raise InvalidInput(f"correspondence radius {radius} must be a non-negative number")
    if max_neighbours < 1:
        raise InvalidInput(f"max_neighbours {max_neighbours} must be at least 1")
    source_centroids = face_centroids(source_warped, source_faces)
    target_centroids = face_centroids(target_warped, target_faces)
    source_normals = face_normals(source_warped, source_faces)
    target_normals = face_normals(target_warped, target_faces)
    tree = point_tree(source_centroids)
    m_t, m_s = len(target_faces), len(source_faces)

    diagonal = bounding_box_diagonal(target_warped)
    pairs = [
        _compatible_pairs(tree, target_centroids[chunk], target_normals[chunk], source_normals,
                          min(max_neighbours, m_s), radius * diagonal, EXACT_MATCH * diagonal)
        for chunk in (slice(first, first + CHUNK) for first in range(0, m_t, CHUNK))
    ]
    rows = np.concatenate([chunk_rows + first for (chunk_rows, _), first
                           in zip(pairs, range(0, m_t, CHUNK))])
    cols = np.concatenate([chunk_cols for _, chunk_cols in pairs])
    count = np.bincount(rows, minlength=m_t)
    return sp.csr_matrix((1.0 / count[rows], (rows, cols)), shape=(m_t, m_s))


def _compatible_pairs(tree: cKDTree, centroids: np.ndarray, normals: np.ndarray,
                      source_normals: np.ndarray, k: int, bound: float,
                      exact: float) -> tuple[np.ndarray, np.ndarray]:
    """(target row, source face) pairs of the compatible faces of some target faces.

    Parameters
    ----------
    tree : cKDTree of the source centroids
    centroids, normals : (c, 3) float arrays of the target faces
    source_normals : (m_s, 3) float array
    k : int, neighbours to look at
    bound, exact : float, the radius and the coincidence distance, absolute

    Returns
    -------
    rows : (p,) int array, indices into ``centroids``
    cols : (p,) int array, source faces
    """
    distance, nearest = tree.query(centroids, k=k, distance_upper_bound=bound, workers=-1)
    distance, nearest = distance.reshape(len(centroids), -1), nearest.reshape(len(centroids), -1)
    within = np.isfinite(distance)
    nearest = np.where(within, nearest, 0)
    facing = np.einsum("ij,ikj->ik", normals, source_normals[nearest]) > 0
    compatible = within & facing
    # A face that lands exactly on a source face has found its match; averaging its
    # neighbours in would only blur it (and would break self-transfer).
    compatible[compatible[:, 0] & (distance[:, 0] <= exact), 1:] = False
    rows, slots = np.nonzero(compatible)
    cols = nearest[rows, slots]
    lonely = np.flatnonzero(~compatible.any(axis=1))
    if len(lonely):
        _, candidates = tree.query(centroids[lonely], k=min(FALLBACK_CANDIDATES, tree.n))
        candidates = candidates.reshape(len(lonely), -1)
        passes = np.einsum("ij,ikj->ik", normals[lonely], source_normals[candidates]) > 0
        # argmax picks the first (nearest) passing candidate, or the nearest when none pass.
        fallback = candidates[np.arange(len(lonely)), np.argmax(passes, axis=1)]
        rows = np.concatenate([rows, lonely])
        cols = np.concatenate([cols, fallback])
    return rows, cols


def map_face_field(correspondence: sp.csr_matrix, field: np.ndarray) -> np.ndarray:
    """A per-face quantity of the source averaged onto the target faces.

    Parameters
    ----------
    correspondence : (m_t, m_s) sparse averaging operator from :func:`compatible_faces`
    field : (m_s, ...) float array, one value (scalar, vector, matrix) per source face

    Returns
    -------
    (m_t, ...) float64 array
    """
    field = np.asarray(field, dtype=np.float64)
    if field.shape[:1] != (correspondence.shape[1],):
        raise InvalidInput(
            f"field has {field.shape[0] if field.ndim else 0} rows, the correspondence "
            f"expects one per source face ({correspondence.shape[1]})"
        )
    flat = field.reshape(len(field), -1)
    return np.asarray(correspondence @ flat).reshape((correspondence.shape[0],) + field.shape[1:])


def map_gradients(correspondence: sp.csr_matrix, gradients: np.ndarray) -> np.ndarray:
    """Source deformation gradients averaged onto the target faces, every frame.

    Parameters
    ----------
    correspondence : (m_t, m_s) sparse averaging operator from :func:`compatible_faces`
    gradients : (k, m_s, 3, 3) float array

    Returns
    -------
    (k, m_t, 3, 3) float64 array
    """
    if gradients.ndim != 4 or gradients.shape[2:] != (3, 3):
        raise InvalidInput(f"gradients have shape {gradients.shape}, expected (k, m, 3, 3)")
    # Frame by frame: moving the face axis first would copy the whole (k, m) field.
    mapped = np.empty((len(gradients), correspondence.shape[0], 3, 3))
    for frame, out in zip(gradients, mapped):
        out[:] = map_face_field(correspondence, frame)
    return mapped


def map_polar_gradients(correspondence: sp.csr_matrix, gradients: PolarGradients) -> PolarGradients:
    """Source gradients and their polar rotations carried onto the target faces.

    A target face with one compatible source face takes that face's gradient
    and rotation as they are; the others average the matrices
    (:func:`map_gradients`) and decompose the averages, once, upstream of
    every scribble.

    Parameters
    ----------
    correspondence : (m_t, m_s) sparse averaging operator from :func:`compatible_faces`
    gradients : PolarGradients, (k, m_s)

    Returns
    -------
    PolarGradients, (k, m_t)
    """
    csr = sp.csr_matrix(correspondence)
    if csr.shape[1] != gradients.n_faces:
        raise InvalidInput(f"the correspondence maps {csr.shape[1]} source faces but the "
                           f"gradients have {gradients.n_faces}; are they of the same source?")
    single = np.diff(csr.indptr) == 1
    source = csr.indices[csr.indptr[:-1][single]]
    if single.all():
        return gradients.take_faces(source)
    averaged = np.flatnonzero(~single)
    mean = csr[averaged]
    matrices = np.empty((gradients.n_frames, csr.shape[0], 3, 3))
    rotations = np.empty((gradients.n_frames, csr.shape[0], 4))
    matrices[:, single] = gradients.matrices[:, source]
    rotations[:, single] = gradients.polar_at(source)[0]
    # Frame by frame, so that no temporary is the size of the whole field.
    for frame in range(gradients.n_frames):
        averages = map_face_field(mean, gradients.matrices[frame])
        matrices[frame, averaged] = averages
        rotations[frame, averaged] = polar_rotations(averages)
    return PolarGradients(matrices, rotations)


@register
class Correspondence(Node):
    """Compatible faces of the warped meshes (3.1.3): close centroids, normals < 90 degrees."""

    type_id = "correspondence"
    inputs = {"source": In(types.Mesh, doc="the warped source (warp.source)"),
              "target": In(types.Mesh, doc="the warped target (warp.target)")}
    outputs = {"correspondence": Out(types.Correspondence,
                                     doc="(m_target, m_source) averaging operator, rows sum to 1")}
    params = {
        "radius": Param("float", RADIUS, range=(0.0, 1.0),
                        doc="centroid distance, as a fraction of the bounding-box diagonal"),
        "max_neighbours": Param("int", MAX_NEIGHBOURS, range=(1, 100000),
                                doc="average at most this many nearest compatible faces"),
    }

    def compute(self, ctx, source, target, radius, max_neighbours):
        return compatible_faces(source.vertices, source.faces, target.vertices, target.faces,
                                radius, max_neighbours)


@register
class MapGradients(Node):
    """A source animation's deformation gradients carried onto the target's faces."""

    type_id = "map_gradients"
    inputs = {"gradients": In(types.Gradients, doc="the source's (gradients node)"),
              "correspondence": In(types.Correspondence)}
    outputs = {"gradients": Out(types.Gradients, doc="(k, m_target), with polar parts")}

    def compute(self, ctx, gradients, correspondence):
        k, m = gradients.n_frames, correspondence.shape[0]
        check_memory(k * m * (9 + 4) * 8, f"mapped gradients of {k} frames x {m} faces")
        return map_polar_gradients(correspondence, gradients)
