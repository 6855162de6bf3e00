"""Correspondence map between warped source and target faces (paper section 3.1.3).

Once :mod:`animsynth.nodes.kernels.warp` has brought both meshes into similar
shapes, a source face is compatible with a target face when their centroids
are close (within ``radius`` times the bounding-box diagonal of the warped
target) and their normals are less than 90 degrees apart (so the two sides of
an armpit do not match). Every target face gets at least one source face: if
none is compatible, the nearest source face whose normal passes the test
(among the few nearest centroids), else simply the nearest (the paper's "we
set the closest one compatible").

The map is a sparse averaging operator A (m_target x m_source, rows sum to
1), built once with a KD-tree. A target face's source deformation gradient is
the weighted row average A D of its compatible faces' gradients. The
weights are a Gaussian kernel in centroid distance measured in face sizes,
whose width follows how well the two meshes agree around the face:

    w_ij = exp(-(d_ij^2 - d_i0^2) / sigma_i^2),   sigma_i = h_i rho_i / SHARPNESS,

with d_ij the distance from target centroid i to compatible source centroid
j, d_i0 the nearest of them, h_i the target face's size (square root of its
area) and rho_i the local misfit: d_k0 / h_k averaged over the target faces
k nearest to i. Where the meshes coincide (a mesh matched to itself, even
written with 9 significant digits or as float32) rho is round-off, sigma is
a vanishing fraction of a face and each face takes its own counterpart
alone, so self-transfer is exact. Where they differ (horse and camel: the
nearest compatible centroid lies 2.5 face sizes away on median) sigma spans
tens of faces and the row is a smooth average of its neighbourhood, which
filters the registration's noise. Between the two the kernel narrows
continuously; no fixed coincidence test decides. Weights below
``WEIGHT_FLOOR`` of the row's largest are dropped.

The average is of the matrices D themselves, not of their rotations: the
faces of one row lie within a few percent of the diagonal of each other and
turn nearly alike, so the mean is close to a rotation times a stretch, and
the least-squares transfer that follows (Sumner & Popovic) fits vertices to
these gradients without needing them to be exact rotations (averaging polar
rotations and stretches separately was measured worse on horse -> camel:
1.54% instead of 1.46% of the diagonal with 107 markers).

Each target face averages at most ``max_neighbours`` source faces, the
nearest ones: on horse -> camel (2% radius, ~210 compatible faces a row
without the cap) 64 nearest give the same transfer error to 0.01% of the
diagonal, at a third of the cost.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.spatial import cKDTree

from animsynth.nodes.kernels.errors import InvalidInput
from animsynth.nodes.kernels.gradients import PolarGradients
from animsynth.nodes.kernels.mesh import (
    bounding_box_diagonal,
    check_mesh,
    face_areas,
    face_centroids,
    face_normals,
    point_tree,
)
from animsynth.nodes.kernels.parallel import threaded_blocks
from animsynth.nodes.kernels.rotations import polar_rotations

RADIUS = 0.02
MAX_NEIGHBOURS = 64

# Target faces matched at a time: their (faces x neighbours) temporaries are 8 MB each.
# A million faces 64k at a time (32 MB temporaries) took 17 s instead of 14 s, in a
# process whose malloc mapped every block from 32 MB up afresh.
CHUNK = 1 << 14

# Kernel width sigma = face size x local misfit / SHARPNESS, i.e. 20 times the local
# distance between the meshes. On horse -> camel that is tens of face sizes, wider
# than the 64 nearest faces: their uniform average, which scores best there
# (sharpness 0.05, 0.1, 0.2: 1.429%, 1.428%, 1.428% of the diagonal with 107 markers
# but 19.9, 20.1, 21.4 folded faces a pose; Gaussians of a few face sizes: 1.47% and
# more). A misfit of round-off (1e-7 face sizes) leaves neighbours weights of exp(-1e10).
SHARPNESS = 0.05

# Target faces (the face and its nearest others) over which the misfit is averaged,
# so that one face whose centroid happens to land on a source centroid of a
# different mesh does not narrow its kernel alone.
MISFIT_NEIGHBOURS = 16

# Kernel weights below this fraction of the row's largest are left out: far below
# any effect on the transfer (self-transfer error ~ leaked weight x 3% of the
# diagonal), and identical meshes keep one entry a row.
WEIGHT_FLOOR = 1e-12

# When no face is within the radius: how many nearest centroids to search for one
# that passes the normal test before settling for the nearest.
FALLBACK_CANDIDATES = 16

# Share of target faces falling back to the nearest source face above which the node
# warns. Some always do where the meshes differ (1% on horse -> camel with 107
# markers), and a layer whose source matches one part of the target leaves the rest
# without counterparts: 10% to 24% in graphs/monster.json (a bird has no legs to
# give the monster's). Half the target without a compatible face is notable.
FALLBACK_WARNING = 0.5


@dataclass(frozen=True)
class FaceMatch:
    """A correspondence operator and what the matching had to settle for.

    Attributes
    ----------
    operator : (m_t, m_s) scipy.sparse.csr_matrix of float64, rows sum to 1
    fell_back : (m_t,) bool array, target faces with no compatible source face
        within the radius, given the nearest one instead
    """

    operator: sp.csr_matrix
    fell_back: np.ndarray


def match_faces(
    source_warped: np.ndarray,
    source_faces: np.ndarray,
    target_warped: np.ndarray,
    target_faces: np.ndarray,
    radius: float = RADIUS,
    max_neighbours: int = MAX_NEIGHBOURS,
) -> FaceMatch:
    """Kernel-weighted compatible faces of every target face (section 3.1.3).

    See the module docstring for the kernel. Distances are compared with face
    sizes and the diagonal only, so the result of inputs scaled by 1000 is the
    same operator.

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
    FaceMatch: the (m_t, m_s) operator, each row's weights summing to 1 over
    its c >= 1 source faces, and the (m_t,) rows that fell back to the nearest.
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
    bound = radius * bounding_box_diagonal(target_warped)
    # Degenerate target faces have no size of their own; the bound stands in, which
    # makes their kernel wide (they carry no weight in the transfer anyway).
    size = np.sqrt(face_areas(target_warped, target_faces))
    size = np.where(size > 0, size, max(bound, np.finfo(float).tiny))

    # Normals gathered by column: ten times faster than (c, k, 3) gathers of rows.
    source_normal_columns = np.ascontiguousarray(source_normals.T)
    chunks = [slice(first, first + CHUNK) for first in range(0, m_t, CHUNK)]
    candidates = [_compatible_candidates(tree, target_centroids[chunk], target_normals[chunk],
                                         source_normal_columns, min(max_neighbours, m_s), bound)
                  for chunk in chunks]
    nearest = np.concatenate([distance.min(axis=1) for distance, _ in candidates])
    fell_back = ~np.isfinite(nearest)
    # Rows without a compatible face count as misfit by the whole radius: their
    # neighbourhood is where the meshes disagree most.
    misfit = np.where(fell_back, bound, nearest) / size
    misfit = _neighbourhood_mean(target_centroids, misfit, MISFIT_NEIGHBOURS)
    width = size * misfit / SHARPNESS
    lonely = np.flatnonzero(fell_back)
    if len(lonely):
        # The fallback face takes a row's first slot at distance 0: weight 1, alone.
        fallback = _fallback_faces(tree, target_centroids[lonely], target_normals[lonely],
                                   source_normals)
        for chunk, (distance, faces) in zip(chunks, candidates):
            inside = (lonely >= chunk.start) & (lonely < chunk.stop)
            distance[lonely[inside] - chunk.start, 0] = 0.0
            faces[lonely[inside] - chunk.start, 0] = fallback[inside]

    counts, cols, weights = zip(*(_kernel_weights(distance, faces, width[chunk])
                                  for chunk, (distance, faces) in zip(chunks, candidates)))
    indptr = np.concatenate([[0], np.cumsum(np.concatenate(counts))])
    index = np.int32 if max(indptr[-1], m_s) < np.iinfo(np.int32).max else np.int64
    operator = sp.csr_matrix((np.concatenate(weights), np.concatenate(cols, dtype=index),
                              indptr.astype(index)), shape=(m_t, m_s))
    operator.sort_indices()
    return FaceMatch(operator, fell_back)


def compatible_faces(
    source_warped: np.ndarray,
    source_faces: np.ndarray,
    target_warped: np.ndarray,
    target_faces: np.ndarray,
    radius: float = RADIUS,
    max_neighbours: int = MAX_NEIGHBOURS,
) -> sp.csr_matrix:
    """Averaging operator from source faces to target faces (section 3.1.3).

    The operator of :func:`match_faces`; same parameters.

    Returns
    -------
    (m_t, m_s) scipy.sparse.csr_matrix of float64, rows sum to 1.
    """
    return match_faces(source_warped, source_faces, target_warped, target_faces,
                       radius, max_neighbours).operator


def _compatible_candidates(tree: cKDTree, centroids: np.ndarray, normals: np.ndarray,
                           source_normal_columns: np.ndarray, k: int,
                           bound: float) -> tuple[np.ndarray, np.ndarray]:
    """The compatible source faces of some target faces among their k nearest.

    Parameters
    ----------
    tree : cKDTree of the source centroids
    centroids, normals : (c, 3) float arrays of the target faces
    source_normal_columns : (3, m_s) float array, the source normals' x, y and z
    k : int, neighbours to look at
    bound : float, the radius, absolute

    Returns
    -------
    distance : (c, k) float array, nearest first among the compatible ones; Inf
        where the slot holds no compatible face
    faces : (c, k) int32 array, the source faces (0 in empty slots)
    """
    distance, nearest = tree.query(centroids, k=k, distance_upper_bound=bound, workers=-1)
    distance, nearest = distance.reshape(len(centroids), -1), nearest.reshape(len(centroids), -1)
    # 32-bit face ids: the candidates of a million target faces take 0.77 GB, not 1 GB.
    nearest = np.where(np.isfinite(distance), nearest, 0).astype(np.int32)
    cosine = source_normal_columns[0][nearest] * normals[:, :1]
    for axis in (1, 2):
        cosine += source_normal_columns[axis][nearest] * normals[:, axis:axis + 1]
    # The tree returns neighbours by distance, so the remaining slots stay in order.
    distance[~(cosine > 0)] = np.inf
    return distance, nearest


def _neighbourhood_mean(points: np.ndarray, values: np.ndarray, k: int) -> np.ndarray:
    """Mean of ``values`` ((c,) float) over each point's k nearest points ((c, 3)), itself
    included; (c,) float array."""
    _, nearest = point_tree(points).query(points, k=min(k, len(points)), workers=-1)
    return values[nearest.reshape(len(points), -1)].mean(axis=1)


def _kernel_weights(distance: np.ndarray, faces: np.ndarray,
                    width: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Gaussian weights of compatible candidates, as rows of the averaging operator.

    Parameters
    ----------
    distance : (c, k) float array from :func:`_compatible_candidates`, Inf where
        the slot holds no compatible face
    faces : (c, k) int array, the candidates' source faces
    width : (c,) float array, sigma of each row (absolute length)

    Returns
    -------
    counts : (c,) int array, the entries of each row; 0 for rows without a
        compatible face
    cols : (p,) int array, source faces, row after row in the slots' order
    weights : (p,) float array, each row's summing to 1
    """
    nearest = distance.min(axis=1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        # d^2 - d0^2 = (d - d0)(d + d0) keeps its digits when the two are close. A zero
        # width (the meshes agree exactly) gives Inf, weight 0, beyond the nearest, and
        # NaN (0 / 0, weight 1) at it and at exact ties.
        exponent = (distance - nearest) * (distance + nearest) / (width[:, None] ** 2)
        weights = np.exp(-np.where(exponent > 0, exponent, 0.0))
    kept = np.isfinite(distance) & (weights > WEIGHT_FLOOR)
    weights[~kept] = 0.0
    # A running sum, not numpy's pairwise one: each row's total is summed entry after
    # entry, nearest first, as it was when the operator's rows were summed from a list.
    total = np.cumsum(weights, axis=1)[:, -1:]
    with np.errstate(invalid="ignore"):
        weights /= total
    return np.count_nonzero(kept, axis=1), faces[kept], weights[kept]


def _fallback_faces(tree: cKDTree, centroids: np.ndarray, normals: np.ndarray,
                    source_normals: np.ndarray) -> np.ndarray:
    """The nearest source face whose normal passes the test, among the few nearest, else
    the nearest: (c,) int array for target faces at ``centroids``, ``normals`` ((c, 3))."""
    _, candidates = tree.query(centroids, k=min(FALLBACK_CANDIDATES, tree.n), workers=-1)
    candidates = candidates.reshape(len(centroids), -1)
    passes = np.einsum("ij,ikj->ik", normals, source_normals[candidates]) > 0
    # argmax picks the first (nearest) passing candidate, or the nearest when none pass.
    return candidates[np.arange(len(centroids)), np.argmax(passes, axis=1)]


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

    A target face with one source face in its row takes that face's gradient
    and rotation as they are; the others take the weighted average of the matrices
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
    matrices = np.empty((gradients.n_frames, csr.shape[0], 3, 3))
    rotations = np.empty((gradients.n_frames, csr.shape[0], 4))

    # Frame by frame, so that no temporary is the size of the whole field; the
    # averages of frames on every core (sparse products release the GIL), the
    # rotations' chunks of a frame on every core (polar_rotations). Every row is
    # averaged, since a copy of the operator's averaged rows would be most of it
    # (540 MB at a million faces); the single rows are then set to their face's own
    # values, which keep the sign of a zero.
    def average(frames: slice) -> None:
        for frame in range(gradients.n_frames)[frames]:
            matrices[frame] = map_face_field(csr, gradients.matrices[frame])

    threaded_blocks(average, gradients.n_frames, 1)
    matrices[:, single] = gradients.matrices[:, source]
    rotations[:, single] = gradients.polar_at(source)[0]
    for frame in range(gradients.n_frames):
        rotations[frame, averaged] = polar_rotations(matrices[frame, averaged])
    return PolarGradients(matrices, rotations)


def fallback_warning(fell_back: np.ndarray, radius: float) -> str | None:
    """The warning for target faces that found no compatible source face, or None.

    Parameters
    ----------
    fell_back : (m_t,) bool array, from :attr:`FaceMatch.fell_back`
    radius : float, the correspondence radius (fraction of the diagonal)

    Returns
    -------
    str or None: None unless more than ``FALLBACK_WARNING`` of the faces fell back
    (a few always do where the meshes differ, e.g. at a camel's hump).
    """
    count, total = int(np.count_nonzero(fell_back)), len(fell_back)
    if total == 0 or count <= FALLBACK_WARNING * total:
        return None
    return (f"{count} of {total} target faces ({100 * count / total:.0f}%) have no compatible "
            f"source face within the radius ({radius:g} of the diagonal) and took the nearest "
            "one: the warped meshes do not overlap there; more markers, the warp's refine "
            "option or a larger radius may help")
