"""Where an animation passes through itself: intersecting face pairs, frame by frame.

Transferring deformations (paper section 3.2.3) keeps every face's shape
but not the distance between parts: a wing swung through the body, or a
leg through its neighbour, is a plausible least-squares answer and an
obvious flaw in the picture. This node finds such frames.

Method. Two triangles that are not coplanar intersect exactly when an edge
of one crosses the other: the segment they share ends on the boundary of
one of them. So every unique edge of the mesh is cast as a ray, from its
first vertex along the edge, through open3d's RaycastingScene
(``list_intersections``: every face the ray meets, through Embree's
bounding volume hierarchy, not only the first), and a hit at a distance
between 0 and the edge's length is a crossing. The crossing edge's faces
and the face crossed make the pairs; pairs of faces that share a vertex do
not count (neighbours touch along their shared vertex or edge, and the
bending at a vertex is not an intersection). No Python loop runs over faces
or edges: one batch of rays a frame, then numpy on the hits.

Limits: coplanar overlapping triangles (rays in their plane) are not
found, and a crossing within float32 round-off (about 1e-7 of the mesh's
size) of an edge's end may go either way. open3d 0.20 cannot move a scene's
vertices, so a frame builds its own scene (a millisecond for 6,000 faces).
"""

from __future__ import annotations

import numpy as np

# Crossings closer than this fraction of the edge to its ends are touches, not crossings.
END_TOLERANCE = 1e-6


def unique_edges(faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Every edge once, and the faces around each.

    Parameters
    ----------
    faces : (m, 3) int array

    Returns
    -------
    edges : (e, 2) int64 array, vertex pairs, smaller id first
    edge_faces : (3 m, 2) int64 array of (edge, face) incidences, sorted by edge
    """
    corners = np.asarray(faces, dtype=np.int64)
    sides = np.sort(corners[:, [[0, 1], [1, 2], [2, 0]]], axis=2).reshape(-1, 2)
    edges, edge_of_side = np.unique(sides, axis=0, return_inverse=True)
    incidences = np.column_stack([edge_of_side.reshape(-1), np.repeat(np.arange(len(corners)), 3)])
    return edges, incidences[np.argsort(incidences[:, 0], kind="stable")]


def share_a_vertex(faces: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Whether faces ``a[i]`` and ``b[i]`` have a vertex in common.

    Parameters
    ----------
    faces : (m, 3) int array
    a, b : (p,) int arrays of face ids

    Returns
    -------
    (p,) bool array
    """
    return (faces[a][:, :, None] == faces[b][:, None, :]).any(axis=(1, 2))


def intersecting_pairs(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """The pairs of faces that pass through each other (faces sharing a vertex excepted).

    Parameters
    ----------
    vertices : (n, 3) float array
    faces : (m, 3) int array

    Returns
    -------
    (p, 2) int64 array of face ids, smaller first, rows sorted and unique
    """
    from animsynth.nodes.kernels.raycast import Scene

    faces = np.asarray(faces, dtype=np.int64)
    vertices = np.asarray(vertices, dtype=np.float64)
    edges, incidences = unique_edges(faces)
    starts = vertices[edges[:, 0]]
    along = vertices[edges[:, 1]] - starts
    length = np.linalg.norm(along, axis=1)
    usable = np.flatnonzero(length > 0)
    ray, crossed, distance = Scene(vertices, faces).all_hits(starts[usable], along[usable])
    edge = usable[ray]
    inside = ((distance > END_TOLERANCE * length[edge])
              & (distance < (1 - END_TOLERANCE) * length[edge]))
    edge, crossed = edge[inside], crossed[inside]
    # Each crossing edge stands for every face around it (two on a manifold mesh).
    first = np.searchsorted(incidences[:, 0], edge, side="left")
    count = np.searchsorted(incidences[:, 0], edge, side="right") - first
    hit = np.repeat(np.arange(len(edge)), count)
    offset = np.arange(count.sum()) - np.repeat(np.cumsum(count) - count, count)
    crossing = incidences[first[hit] + offset, 1]
    crossed = crossed[hit]
    apart = ~share_a_vertex(faces, crossing, crossed)
    pairs = np.sort(np.column_stack([crossing[apart], crossed[apart]]), axis=1)
    return np.unique(pairs, axis=0) if len(pairs) else np.zeros((0, 2), dtype=np.int64)


def animation_intersections(frames: np.ndarray, faces: np.ndarray, progress=None,
                            ) -> list[np.ndarray]:
    """:func:`intersecting_pairs` of every frame.

    Parameters
    ----------
    frames : (k, n, 3) float array
    faces : (m, 3) int array
    progress : callable (done, total) or None

    Returns
    -------
    list of k (p_f, 2) int64 arrays
    """
    pairs = []
    for f, positions in enumerate(frames):
        pairs.append(intersecting_pairs(positions, faces))
        if progress is not None:
            progress(f + 1, len(frames))
    return pairs


def new_pairs(pairs: np.ndarray, rest: np.ndarray) -> np.ndarray:
    """Rows of ``pairs`` that are not rows of ``rest``.

    Parameters
    ----------
    pairs, rest : (p, 2), (r, 2) int arrays

    Returns
    -------
    (q, 2) int64 array
    """
    if len(rest) == 0 or len(pairs) == 0:
        return np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
    width = max(int(pairs.max()), int(rest.max())) + 1
    known = np.isin(pairs[:, 0] * width + pairs[:, 1], rest[:, 0] * width + rest[:, 1])
    return pairs[~known]
