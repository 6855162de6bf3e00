"""Scribbles on the target and intelligent scribbling (paper section 3.2.1).

A raw scribble is whatever the user marked: face ids, vertex ids, spheres
(centre, radius) and brush strokes (3D polylines with a radius).
:func:`scribble_mask` resolves it into one boolean per face; a face is
scribbled when any part of the scribble reaches it:

- a vertex id marks every face that uses the vertex;
- a sphere or a stroke marks the faces whose centroid is inside it (within
  the radius of the centre, or of the polyline).

Radii are lengths in the mesh's own units, as the brush is drawn on it.

:func:`selected_faces` is the paper's intelligent scribbling: a stiff part is
selected entirely when more than half of its faces are scribbled, otherwise
not at all. Flexible faces are never selected: they are the ones Eq. 5
blends across (section 3.2.2), whether or not the brush touched them, so a
careless stroke across a joint cannot make the joint copy one side.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

import numpy as np

from animsynth.nodes.kernels.errors import InvalidInput
from animsynth.nodes.kernels.mesh import face_centroids


def _indices(values: Iterable[int], count: int, what: str) -> np.ndarray:
    ids = np.asarray(list(values) if not isinstance(values, np.ndarray) else values)
    if ids.size == 0:
        return np.zeros(0, dtype=np.int64)
    if not np.issubdtype(ids.dtype, np.integer):
        raise InvalidInput(f"scribble {what} ids must be integers, got dtype {ids.dtype}")
    ids = ids.ravel()
    bad = (ids < 0) | (ids >= count)
    if bad.any():
        raise InvalidInput(
            f"scribble {what} id {int(ids[bad][0])} out of range for {count} {what}s"
        )
    return ids.astype(np.int64)


def faces_using_vertices(faces: np.ndarray, vertex_ids: np.ndarray, n_vertices: int) -> np.ndarray:
    """Faces that use any of the given vertices.

    Parameters
    ----------
    faces : (m, 3) int array
    vertex_ids : (q,) int array
    n_vertices : int

    Returns
    -------
    (m,) bool array
    """
    marked = np.zeros(n_vertices, dtype=bool)
    marked[_indices(vertex_ids, n_vertices, "vertex")] = True
    return marked[faces].any(axis=1)


def faces_in_spheres(points: np.ndarray, centers: np.ndarray, radii: np.ndarray) -> np.ndarray:
    """Which points lie inside any of the spheres.

    Parameters
    ----------
    points : (m, 3) float array, e.g. face centroids
    centers : (s, 3) float array
    radii : (s,) float array

    Returns
    -------
    (m,) bool array
    """
    inside = np.zeros(len(points), dtype=bool)
    for center, radius in zip(centers, radii):
        offset = points - center
        inside |= np.einsum("ij,ij->i", offset, offset) <= radius * radius
    return inside


def faces_near_polyline(points: np.ndarray, polyline: np.ndarray, radius: float) -> np.ndarray:
    """Which points lie within ``radius`` of a polyline (a brush stroke).

    Parameters
    ----------
    points : (m, 3) float array, e.g. face centroids
    polyline : (p, 3) float array, p >= 1 (one point is a sphere)
    radius : float

    Returns
    -------
    (m,) bool array
    """
    polyline = np.asarray(polyline, dtype=np.float64).reshape(-1, 3)
    starts = polyline[:-1] if len(polyline) > 1 else polyline
    ends = polyline[1:] if len(polyline) > 1 else polyline
    near = np.zeros(len(points), dtype=bool)
    for start, end in zip(starts, ends):
        along = end - start
        length2 = along @ along
        t = np.clip((points - start) @ along / length2, 0, 1) if length2 > 0 else 0.0
        closest = start + np.multiply.outer(t, along)
        near |= np.sum((points - closest) ** 2, axis=-1) <= radius * radius
    return near


def scribble_mask(
    vertices: np.ndarray,
    faces: np.ndarray,
    face_ids: Sequence[int] = (),
    vertex_ids: Sequence[int] = (),
    spheres: Sequence[tuple[Sequence[float], float]] = (),
    strokes: Sequence[tuple[Sequence[Sequence[float]], float]] = (),
) -> np.ndarray:
    """Faces marked by a raw scribble: the union of all its parts.

    Parameters
    ----------
    vertices : (n, 3) float array
    faces : (m, 3) int array
    face_ids : sequence of int, faces marked directly
    vertex_ids : sequence of int, every face using one is marked
    spheres : sequence of (center (3,), radius); faces with centroid inside are marked
    strokes : sequence of (polyline (p, 3), radius); faces with centroid within
        the radius of the polyline are marked

    Returns
    -------
    (m,) bool array
    """
    m = len(faces)
    mask = np.zeros(m, dtype=bool)
    mask[_indices(face_ids, m, "face")] = True
    if len(vertex_ids):
        mask |= faces_using_vertices(faces, np.asarray(vertex_ids), len(vertices))
    if len(spheres) or len(strokes):
        centroids = face_centroids(vertices, faces)
    if len(spheres):
        centers = np.array([center for center, _ in spheres], dtype=np.float64).reshape(-1, 3)
        radii = np.array([radius for _, radius in spheres], dtype=np.float64)
        _check_geometry(centers, radii, "sphere")
        mask |= faces_in_spheres(centroids, centers, radii)
    for polyline, radius in strokes:
        polyline = np.asarray(polyline, dtype=np.float64).reshape(-1, 3)
        _check_geometry(polyline, np.array([radius], dtype=np.float64), "stroke")
        mask |= faces_near_polyline(centroids, polyline, float(radius))
    return mask


def _check_geometry(points: np.ndarray, radii: np.ndarray, what: str) -> None:
    if len(points) == 0:
        raise InvalidInput(f"scribble {what} has no points")
    if not (np.isfinite(points).all() and np.isfinite(radii).all()):
        raise InvalidInput(f"scribble {what} has NaN or Inf coordinates or radius")
    if (radii < 0).any():
        raise InvalidInput(f"scribble {what} radius {float(radii.min())} is negative")


def selected_faces(parts: np.ndarray, scribbled: np.ndarray) -> np.ndarray:
    """Intelligent scribbling: whole stiff parts, selected by majority.

    Parameters
    ----------
    parts : (m,) int array, stiff part per face, -1 flexible (``partition.stiff_parts``)
    scribbled : (m,) bool array, from :func:`scribble_mask`

    Returns
    -------
    (m,) bool array; True on every face of each stiff part of which more than
    half the faces are scribbled; False on flexible faces.
    """
    parts = np.asarray(parts)
    scribbled = np.asarray(scribbled, dtype=bool)
    if parts.shape != scribbled.shape or parts.ndim != 1:
        raise InvalidInput(
            f"partition has shape {parts.shape} but scribble has {scribbled.shape}: "
            "they must describe the same faces"
        )
    stiff = parts >= 0
    n_parts = int(parts.max(initial=-1)) + 1
    size = np.bincount(parts[stiff], minlength=n_parts)
    marked = np.bincount(parts[stiff], weights=scribbled[stiff], minlength=n_parts)
    majority = 2 * marked > size
    selected = np.zeros(len(parts), dtype=bool)
    selected[stiff] = majority[parts[stiff]]
    return selected


def selection_warning(parts: np.ndarray, scribbled: np.ndarray, selected: np.ndarray) -> str | None:
    """Why a selection is probably not what its scribble meant, or None.

    Parameters
    ----------
    parts : (m,) int array, stiff part per face, -1 flexible
    scribbled : (m,) bool array, the raw scribble
    selected : (m,) bool array, :func:`selected_faces` of the two

    Returns
    -------
    str: the scribble marks nothing; it selects nothing (naming the stiff part
    that outvoted it: the part it covers most and the share it covers); or it
    selects every stiff part. None otherwise.
    """
    stiff = parts >= 0
    if not scribbled.any():
        return "the scribble marks no face, so nothing is selected: check its units and place"
    if stiff.any() and np.array_equal(selected, stiff):
        return (f"the selection is every stiff part ({int(stiff.sum())} of {len(parts)} faces): "
                "the layer replaces the base everywhere")
    if selected.any():
        return None
    touched = parts[scribbled & stiff]
    flexible = int((scribbled & ~stiff).sum())
    if len(touched) == 0:
        return (f"the scribble marks {int(scribbled.sum())} faces, all flexible, so nothing is "
                "selected: only stiff parts are selected; raise the partition's gamma")
    marked = np.bincount(touched, minlength=int(parts.max()) + 1)
    size = np.bincount(parts[stiff], minlength=len(marked))
    part = int(np.argmax(marked))
    return (f"the scribble marks {int(scribbled.sum())} faces but selects none: a stiff part is "
            f"selected when more than half of it is marked, and the part it marks most "
            f"(part {part}, {size[part]} faces) is only {marked[part] / size[part]:.0%} marked"
            + (f" ({flexible} marked faces are flexible and never selected)" if flexible else "")
            + "; cover more of that part, or lower the partition's gamma to cut smaller parts")


def is_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def parse_spheres(spheres: list) -> list[tuple[list[float], float]]:
    """``[[x, y, z, radius], ...]`` from a graph file as (center, radius) pairs."""
    if any(not isinstance(s, list) or len(s) != 4 for s in spheres):
        raise InvalidInput("spheres: expected a list of [x, y, z, radius]")
    return [(s[:3], s[3]) for s in spheres]


def parse_strokes(strokes: list) -> list[tuple[list, float]]:
    """``[{"points": [[x, y, z], ...], "radius": r}, ...]`` as (polyline, radius) pairs."""
    if any(not isinstance(s, dict) or set(s) != {"points", "radius"} for s in strokes):
        raise InvalidInput('strokes: expected a list of {"points": [[x, y, z], ...], "radius": r}')
    return [(s["points"], s["radius"]) for s in strokes]
