"""Marker proposals (paper section 3.1.1, Fig. 3): where a new marker pair matters most.

The paper colours the source by its flexibility (Eq. 1, :mod:`.indicator`)
and leaves the choice to the user: markers belong where the deformation
changes from face to face (the joints), and rigid regions (the horse's
head) need none. The studio goes one step further and proposes vertices,
in the order a user reading Fig. 3 would place them:

1. Each vertex takes the area-weighted mean flexibility of the faces
   around it (:func:`vertex_flexibility`); weighting by area keeps slivers
   from deciding.
2. Greedy picks. Every vertex v scores

       score(v) = flexibility(v) * (1 - exp(-d(v)^2 / s^2)),

   where d(v) is the geodesic distance from v to the nearest existing
   marker or earlier pick, and s is ``spacing`` times the mesh's
   bounding-box diagonal. The best-scoring vertex is picked and the
   distances updated, so a joint that a marker already holds scores
   little and the proposals spread over the joints instead of crowding
   the most flexible one. The distance is geodesic (the heat method of
   :func:`~.weights.heat_method_distance`), not Euclidean, because parts
   that are close in space but not on the surface (a horse's two front
   legs, the two sides of a thin wing) each need their own markers.
3. Picking stops after ``count`` proposals, or earlier when no vertex
   scores above 0: what is left does not bend, or every place that does is
   held.

The target vertex of each proposal comes from the warp (3.1.2), which
brings both meshes into similar shapes pinned at the markers: the warped
target's vertex nearest the warped source vertex, facing the same way
(:func:`warped_partners`), as the warp's own surface fit matches them.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from animsynth.nodes.kernels.errors import InvalidInput
from animsynth.nodes.kernels.mesh import (
    bounding_box_diagonal,
    check_mesh,
    face_areas,
    point_tree,
    vertex_components,
    vertex_normals,
)
from animsynth.nodes.kernels.warp import FIT_CANDIDATES
from animsynth.nodes.kernels.weights import heat_distance_solver, heat_method_distance

# The falloff's length s, of the bounding-box diagonal. On Sumner's horse a leg is about
# 3% of the diagonal across, so a marker on a fetlock covers the whole joint (its far
# side, half way round, scores a fifth), while the knee, 13% of the diagonal above it,
# still scores 80%.
SPACING = 0.1


def vertex_flexibility(vertices: np.ndarray, faces: np.ndarray,
                       face_flexibility: np.ndarray) -> np.ndarray:
    """The flexibility of every vertex: the area-weighted mean of its faces'.

    Parameters
    ----------
    vertices : (n, 3) float array
    faces : (m, 3) int array
    face_flexibility : (m,) float array, >= 0 (the indicator)

    Returns
    -------
    (n,) float64 array; 0 for vertices without faces (or only degenerate ones).
    """
    weights = np.repeat(face_areas(vertices, faces), 3)
    total = np.bincount(faces.ravel(), weights=weights * np.repeat(face_flexibility, 3),
                        minlength=len(vertices))
    area = np.bincount(faces.ravel(), weights=weights, minlength=len(vertices))
    return np.divide(total, area, out=np.zeros(len(vertices)), where=area > 0)


def surface_distances(vertices: np.ndarray,
                      faces: np.ndarray) -> Callable[[np.ndarray], np.ndarray]:
    """Geodesic distance of every vertex from the nearest of some source vertices (heat
    method), as a function of the sources: the mesh's operators are factored once.

    Solved on the vertices the faces use, scaled to a unit bounding-box
    diagonal so that the answer does not depend on the mesh's units, and
    scaled back.

    Parameters
    ----------
    vertices : (n, 3) float array
    faces : (m, 3) int array

    Returns
    -------
    callable, sources ((s,) int array of vertex ids, at least one, each used by a
    face) -> (n,) float64 array, in the vertices' units; Inf on pieces of the mesh
    without a source and at vertices no face uses.
    """
    used, compact = np.unique(faces, return_inverse=True)
    compact = compact.reshape(faces.shape)
    diagonal = bounding_box_diagonal(vertices[used]) or 1.0
    points = (vertices[used] - vertices[used].min(axis=0)) / diagonal
    solver = heat_distance_solver(points, compact)
    _, piece = vertex_components(len(vertices), faces)

    def distance_from(sources: np.ndarray) -> np.ndarray:
        distance = np.full(len(vertices), np.inf)
        distance[used] = diagonal * heat_method_distance(
            points, compact, np.searchsorted(used, sources), solver)
        # The heat method gives numbers on pieces that no heat reaches, too; they mean nothing.
        return np.where(np.isin(piece, piece[sources]), distance, np.inf)

    return distance_from


def surface_distance(vertices: np.ndarray, faces: np.ndarray, sources: np.ndarray) -> np.ndarray:
    """:func:`surface_distances` from one set of sources: (n,) float64 array."""
    return surface_distances(vertices, faces)(sources)


def marker_proposals(vertices: np.ndarray, faces: np.ndarray, face_flexibility: np.ndarray,
                     markers: np.ndarray, count: int, spacing: float = SPACING) -> np.ndarray:
    """Source vertices where new markers matter most, most important first (see the module
    docstring for the rule).

    Parameters
    ----------
    vertices : (n, 3) float array, the source's reference mesh
    faces : (m, 3) int array
    face_flexibility : (m,) float array, >= 0, the indicator (Eq. 1) of every face
    markers : (p,) int array, the source vertices that markers hold already (may be empty)
    count : int >= 0, the most proposals wanted
    spacing : float > 0, the falloff's length s, of the bounding-box diagonal

    Returns
    -------
    (q,) int64 array of vertex ids, q <= count, none of them a marker, all different;
    fewer than ``count`` when no other vertex scores above 0.

    Raises
    ------
    InvalidInput
        a bad mesh, a flexibility of the wrong shape, negative or not finite, a
        marker out of range, a negative count or a spacing that is not positive.

    Examples
    --------
    Two triangles, the flexible one on the right: the first proposal is its free corner.

    >>> vertices = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]])
    >>> faces = np.array([[0, 1, 2], [2, 1, 3]])
    >>> marker_proposals(vertices, faces, np.array([0.0, 1.0]), np.array([], int), 1)
    array([3])
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces)
    check_mesh(vertices, faces, "source")
    flexibility = np.asarray(face_flexibility, dtype=np.float64)
    if flexibility.shape != (len(faces),):
        raise InvalidInput(f"face_flexibility has shape {flexibility.shape}, expected "
                           f"({len(faces)},): one value per face of the source")
    if not (np.isfinite(flexibility).all() and (flexibility >= 0).all()):
        raise InvalidInput("face_flexibility must be finite and >= 0 (the indicator)")
    markers = np.asarray(markers)
    if markers.size and (markers.ndim != 1 or not np.issubdtype(markers.dtype, np.integer)
                         or markers.min() < 0 or markers.max() >= len(vertices)):
        raise InvalidInput(f"markers must be source vertex ids in 0..{len(vertices) - 1}")
    if isinstance(count, bool) or not isinstance(count, (int, np.integer)) or count < 0:
        raise InvalidInput(f"count must be a whole number >= 0, got {count!r}")
    if not (np.isfinite(spacing) and spacing > 0):
        raise InvalidInput(f"spacing {spacing} must be a positive number (of the diagonal)")

    weight = vertex_flexibility(vertices, faces, flexibility)
    scale = spacing * (bounding_box_diagonal(vertices) or 1.0)
    held = markers.astype(np.int64).ravel()
    # A marker on a vertex no face uses holds nothing on the surface.
    held = held[np.isin(held, faces)]
    distance_from = surface_distances(vertices, faces)
    distance = distance_from(held) if len(held) else np.full(len(vertices), np.inf)
    picks: list[int] = []
    while len(picks) < count:
        score = weight * -np.expm1(-(distance / scale) ** 2)
        best = int(np.argmax(score))
        if not score[best] > 0:
            break
        picks.append(best)
        if len(picks) < count:
            distance = np.minimum(distance, distance_from(np.array([best])))
    return np.array(picks, dtype=np.int64)


def warped_partners(source_warped: np.ndarray, source_faces: np.ndarray,
                    target_warped: np.ndarray, target_faces: np.ndarray,
                    source_ids: np.ndarray) -> np.ndarray:
    """The target vertex matching each of some source vertices, through the warp.

    The warped target's vertex nearest the warped source vertex among the
    ``FIT_CANDIDATES`` nearest whose normal is less than 90 degrees from the
    source vertex's (so that a thin part's other side is not taken), else the
    nearest: the warp's own closest-point rule.

    Parameters
    ----------
    source_warped : (n_s, 3) float array, the warp's source output
    source_faces : (m_s, 3) int array
    target_warped : (n_t, 3) float array, the warp's target output
    target_faces : (m_t, 3) int array
    source_ids : (k,) int array of source vertex ids

    Returns
    -------
    (k,) int64 array of target vertex ids
    """
    source_ids = np.asarray(source_ids, dtype=np.int64)
    if not len(source_ids):
        return np.zeros(0, dtype=np.int64)
    _, candidates = point_tree(target_warped).query(
        source_warped[source_ids], k=min(FIT_CANDIDATES, len(target_warped)))
    candidates = candidates.reshape(len(source_ids), -1)
    normals = vertex_normals(source_warped, source_faces)[source_ids]
    facing = np.einsum("ij,ikj->ik", normals,
                       vertex_normals(target_warped, target_faces)[candidates]) > 0
    # argmax finds the first facing candidate, nearest first; none facing gives column 0.
    return candidates[np.arange(len(source_ids)), np.argmax(facing, axis=1)].astype(np.int64)
