"""Warping source and target into similar shapes (paper section 3.1.2, Eqs. 2-4).

Each mesh is replaced by its least squares mesh (Sorkine & Cohen-Or 2004):
the vertex positions V' minimizing

    ||L V'||^2 + sum_{c in C} w |c' - c|^2                         (Eq. 2)

where L is the mean-value Laplacian of the mesh (Eq. 3) and the markers C
are softly held, with weight w = 10000, at the *target* markers' positions,
for the source and for the target alike. Both results are smooth shapes
pinned at the same points, so nearby faces of the two can be matched by
centroid distance (section 3.1.3).

Eq. 4 writes this as the over-determined system [L; w C] V' = [0; w c]. L is
not symmetric, so it is solved through its normal equations

    (L^T L + w C^T C) V' = w C^T c,

which are symmetric positive definite once every connected part of the mesh
has a marker, and are factored once (:class:`~animsynth.nodes.kernels.linalg.SPDSolver`).

Scale. L carries 1/length (its weights divide by edge lengths) while the
marker term carries length^2, so the balance between the two, and with it
the result, would depend on the mesh's units. Every mesh is therefore scaled
to a unit bounding-box diagonal to build L and the marker positions are
measured in units of the target's diagonal; the warp of inputs scaled by
1000 is the warp scaled by 1000.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from animsynth.nodes.kernels.errors import InvalidInput
from animsynth.nodes.kernels.gradients import degenerate_faces
from animsynth.nodes.kernels.linalg import DiagonalShifts
from animsynth.nodes.kernels.mesh import (
    bounding_box_diagonal,
    check_mesh,
    face_areas,
    point_tree,
    vertex_normals,
)

MARKER_WEIGHT = 1e4

# Closest-point weights of the surface fit, one solve each, on unit-diagonal
# meshes: a gentle start lets the markers and the smoothness settle the shape
# before the fit pulls hard (as in Sumner & Popovic's correspondence phase).
# The last weight is repeated: each repeat re-matches the closest points, and five
# steps at 1000 let the fit converge (horse -> camel: 1.46% -> 1.43% of the diagonal
# with 107 markers, 1.79% -> 1.73% with 17); pulling harder than 1000 folded more.
FIT_SCHEDULE = (1.0, 3.0, 10.0, 30.0, 100.0, 300.0, 1000.0, 1000.0, 1000.0, 1000.0, 1000.0)

# Markers closer than this many edge lengths (the mean length of the edges at the
# two vertices) on one mesh are crowded there...
CROWDED_EDGES = 2.0
# ... and worth a warning when, relative to the meshes' diagonals, they lie more
# than this many times farther apart on the other mesh: the warp must stretch the
# few faces between them by that factor (or tear them). Close on both meshes is
# harmless, and different proportions are normal: the horse -> camel set has a pair
# 0.7 edge lengths apart on the horse and 1.1 on the camel, and one 1.7 edge lengths
# apart on the camel that is 4 times farther apart on the horse.
CROWDED_SPREAD = 10.0

# A warped mesh whose surface area is below this fraction of the target's (or above
# its inverse) has collapsed to next to nothing (markers on a few nearby points).
# Least squares meshes always shrink between markers, and by much with few markers:
# to 63% of the camel's area with the 107 horse -> camel markers, 30% with 17, and
# to 4% to 33% in graphs/monster.json, whose layers each match one part of the
# monster with a handful of landmarks and work as intended; so only a far smaller
# ratio is a sign of a broken warp.
COLLAPSED_AREA = 0.02

# How many nearest target vertices to look among for one with a compatible normal.
FIT_CANDIDATES = 8


def mean_value_laplacian(vertices: np.ndarray, faces: np.ndarray) -> sp.csr_matrix:
    """Mean-value Laplacian of Eq. 3.

    L_ij = (tan(a_ij / 2) + tan(b_ij / 2)) / |v_i - v_j| for every edge {i, j},
    where a_ij and b_ij are the angles at v_i of the two faces on the edge
    (Fig. 6), and L_ii = -sum_j L_ij. The half-angle tangent of the angle t
    between the edge vectors a, b at v_i is computed as
    |a x b| / (|a| |b| + a . b), which is stable for small and large angles.

    Degenerate faces (zero area, relative to the largest face) contribute
    nothing: their angles and edge lengths can be 0 or pi and 0, which would
    give Inf. A vertex that no other face uses gets an empty row.

    Parameters
    ----------
    vertices : (n, 3) float array
    faces : (m, 3) int array

    Returns
    -------
    (n, n) scipy.sparse.csr_matrix of float64, not symmetric; rows sum to 0.
    """
    usable = faces[~degenerate_faces(vertices, faces)]
    corner = np.concatenate([usable, np.roll(usable, -1, axis=1), np.roll(usable, -2, axis=1)])
    i, j, k = corner.T
    a = vertices[j] - vertices[i]
    b = vertices[k] - vertices[i]
    length_a = np.linalg.norm(a, axis=1)
    length_b = np.linalg.norm(b, axis=1)
    tan_half = np.linalg.norm(np.cross(a, b), axis=1) / (
        length_a * length_b + np.einsum("ij,ij->i", a, b)
    )
    rows = np.concatenate([i, i])
    cols = np.concatenate([j, k])
    weights = np.concatenate([tan_half / length_a, tan_half / length_b])
    n = len(vertices)
    off_diagonal = sp.csr_matrix((weights, (rows, cols)), shape=(n, n))
    return (off_diagonal - sp.diags(np.asarray(off_diagonal.sum(axis=1)).ravel())).tocsr()


def check_markers(markers: np.ndarray, n_source: int, n_target: int) -> np.ndarray:
    """Marker pairs as a clean int array, or a clear error.

    Parameters
    ----------
    markers : (q, 2) int array-like, rows (source vertex, target vertex), 0-based
    n_source, n_target : int, vertex counts of the two meshes

    Returns
    -------
    (q, 2) int64 array
    """
    markers = np.asarray(markers)
    if markers.ndim != 2 or markers.shape[1] != 2 or len(markers) == 0:
        raise InvalidInput(f"markers have shape {markers.shape}, expected (q, 2) with q >= 1")
    if not np.issubdtype(markers.dtype, np.integer):
        raise InvalidInput(f"markers must be integer vertex indices, got dtype {markers.dtype}")
    for column, (side, n) in enumerate([("source", n_source), ("target", n_target)]):
        bad = (markers[:, column] < 0) | (markers[:, column] >= n)
        if bad.any():
            row = int(np.flatnonzero(bad)[0])
            raise InvalidInput(
                f"marker {row}: {side} vertex {int(markers[row, column])} out of range "
                f"for {n} vertices"
            )
    return markers.astype(np.int64)


def least_squares_mesh(
    vertices: np.ndarray,
    faces: np.ndarray,
    constrained: np.ndarray,
    positions: np.ndarray,
    weight: float = MARKER_WEIGHT,
    unit: float | None = None,
) -> np.ndarray:
    """Least squares mesh (Eqs. 2-4) with soft positional constraints.

    One solve of :class:`LeastSquaresMesh`; see there.

    Parameters
    ----------
    vertices : (n, 3) float array
    faces : (m, 3) int array
    constrained : (q,) int array, constrained vertex indices (repeats add up)
    positions : (q, 3) float array, where they are held
    weight : float or (q,) float array, w of Eq. 2, per constraint if an array
    unit : float, the length of the positions' space that counts as 1;
        default the bounding-box diagonal of ``vertices``

    Returns
    -------
    (n, 3) float64 array
    """
    return LeastSquaresMesh(vertices, faces, unit).solve(constrained, positions, weight)


class LeastSquaresMesh:
    """Least squares meshes (Eqs. 2-4) of one mesh, for one set of constraints after another.

    L is built on the mesh scaled to a unit bounding-box diagonal; the
    positions, and the result, are measured in ``unit`` (so w means the same
    for meshes of any size). L and L^T L are built once; every set of
    constraints changes only the diagonal of the normal equations, so their
    sparsity pattern stays and a big system's factorization reuses its
    analysis (:class:`~animsynth.nodes.kernels.linalg.DiagonalShifts`): the surface fit's eleven solves
    at a million triangles.

    Vertices that no usable face references have no Laplacian row or column;
    unless constrained they would make the system singular, so they keep
    their own position (scaled by ``unit`` over the mesh's diagonal). A
    connected part of the mesh without any constraint has no defined
    position at all and is rejected.

    Parameters
    ----------
    vertices : (n, 3) float array
    faces : (m, 3) int array
    unit : float, the length of the positions' space that counts as 1;
        default the bounding-box diagonal of ``vertices``
    """

    def __init__(self, vertices: np.ndarray, faces: np.ndarray, unit: float | None = None) -> None:
        check_mesh(vertices, faces)
        self.diagonal = bounding_box_diagonal(vertices)
        if self.diagonal <= 0:
            raise InvalidInput("mesh has a zero bounding box: all vertices coincide")
        self.unit = self.diagonal if unit is None else float(unit)
        if not (np.isfinite(self.unit) and self.unit > 0):
            raise InvalidInput(f"unit length {self.unit} must be positive and finite")
        self.vertices, self.faces = vertices, faces
        self.laplacian = mean_value_laplacian(vertices / self.diagonal, faces)
        self._normal_equations = DiagonalShifts(self.laplacian.T @ self.laplacian)
        # Rows and columns of L are non-empty for exactly the vertices of usable faces.
        self.connected = np.diff(self.laplacian.indptr) > 0
        self.parts = connected_components(self.laplacian, directed=False)[1]

    def solve(
        self, constrained: np.ndarray, positions: np.ndarray, weight: float | np.ndarray = MARKER_WEIGHT
    ) -> np.ndarray:
        """The vertices minimizing Eq. 2 with these constraints.

        Parameters
        ----------
        constrained : (q,) int array, constrained vertex indices (repeats add up)
        positions : (q, 3) float array, where they are held, in ``unit``
        weight : float or (q,) float array, w of Eq. 2, per constraint if an array

        Returns
        -------
        (n, 3) float64 array, in ``unit``
        """
        positions = np.asarray(positions, dtype=np.float64)
        if not np.isfinite(positions).all():
            raise InvalidInput("marker positions contain NaN or Inf")
        n = len(self.vertices)
        weight = np.broadcast_to(np.asarray(weight, dtype=np.float64), (len(constrained),))
        pull = np.bincount(constrained, weights=weight, minlength=n)
        isolated = ~self.connected & (pull == 0)
        _reject_unconstrained_parts(self.parts, self.connected, pull > 0)

        solver = self._normal_equations.factor(pull + isolated)
        rhs = np.zeros((n, 3))
        np.add.at(rhs, constrained, weight[:, None] * positions / self.unit)
        rhs[isolated] = self.vertices[isolated] / self.diagonal
        return solver.solve(rhs) * self.unit


def _reject_unconstrained_parts(part: np.ndarray, connected: np.ndarray, held: np.ndarray) -> None:
    held_parts = np.bincount(part[held], minlength=part.max() + 1) > 0
    loose = connected & ~held_parts[part]
    if loose.any():
        first = int(np.flatnonzero(loose)[0])
        raise InvalidInput(
            f"a connected part of {int((part == part[first]).sum())} vertices "
            f"(vertex {first} among them) has no marker: its warp is undefined; "
            "add a marker on it or remove it"
        )


def warp_meshes(
    source_vertices: np.ndarray,
    source_faces: np.ndarray,
    target_vertices: np.ndarray,
    target_faces: np.ndarray,
    markers: np.ndarray,
    weight: float = MARKER_WEIGHT,
    refine: bool = True,
) -> tuple[np.ndarray, np.ndarray]:
    """Both meshes warped to the target markers' positions (section 3.1.2).

    With ``refine`` the warped source is then fitted to the warped target's
    surface by :func:`fit_to_surface` (not in the paper; helps sparse markers).

    Parameters
    ----------
    source_vertices : (n_s, 3) float array
    source_faces : (m_s, 3) int array
    target_vertices : (n_t, 3) float array
    target_faces : (m_t, 3) int array
    markers : (q, 2) int array, rows (source vertex, target vertex)
    weight : float, w of Eq. 2, on meshes scaled to a unit diagonal
    refine : bool, follow with the closest-point fit

    Returns
    -------
    source_warped : (n_s, 3) float64 array
    target_warped : (n_t, 3) float64 array, in the target's coordinates
    """
    check_mesh(source_vertices, source_faces, "source")
    check_mesh(target_vertices, target_faces, "target")
    markers = check_markers(markers, len(source_vertices), len(target_vertices))
    positions = target_vertices[markers[:, 1]]
    unit = bounding_box_diagonal(target_vertices)
    # The target first: its factor is released before the source's, which the fit keeps,
    # is made, so one factor's memory serves both (0.7 GB at a million triangles).
    target = least_squares_mesh(target_vertices, target_faces, markers[:, 1], positions, weight, unit)
    source_mesh = LeastSquaresMesh(source_vertices, source_faces, unit)
    source = source_mesh.solve(markers[:, 0], positions, weight)
    if refine:
        source = fit_to_surface(source_mesh, source, target_vertices, target_faces, target,
                                markers, weight=weight)
    return source, target


def fit_to_surface(
    source: LeastSquaresMesh,
    source_warped: np.ndarray,
    target_vertices: np.ndarray,
    target_faces: np.ndarray,
    target_warped: np.ndarray,
    markers: np.ndarray,
    schedule: tuple[float, ...] = FIT_SCHEDULE,
    weight: float = MARKER_WEIGHT,
) -> np.ndarray:
    """The warped source refined by iterated closest points onto the warped target.

    Not in the paper: an option for sparse markers, after Sumner & Popovic's
    correspondence fit. Each step adds to Eq. 2 a term c |v'_i - p_i|^2 for
    every source vertex, where p_i is v'_i projected onto the tangent plane of
    the nearest warped-target vertex whose normal is less than 90 degrees
    from v'_i's (point-to-plane matching, so the source slides along the
    surface instead of clumping on target vertices); vertices without such a
    neighbour are left free. c grows over ``schedule``, then holds while the
    closest points settle. On horse -> camel it brings the transfer error from
    2.35% to 1.72% of the camel's diagonal with 17 markers, where the plain
    warp collapses both meshes to sheets and threads, and from 1.55% to 1.43%
    with 107; it is the warp node's default.

    Parameters
    ----------
    source : LeastSquaresMesh of the source mesh, in the target's unit (its
        Laplacian, and its factorization's analysis, serve every step)
    source_warped : (n_s, 3) float array, from :func:`warp_meshes`
    target_vertices : (n_t, 3) float array, the target mesh: the markers are held at
        its marker vertices and its bounding-box diagonal is the unit length
    target_faces : (m_t, 3) int array
    target_warped : (n_t, 3) float array, from :func:`warp_meshes`
    markers : (q, 2) int array, rows (source vertex, target vertex)
    schedule : closest-point weights c, one solve each, on unit-diagonal meshes
    weight : float, marker weight w of Eq. 2

    Returns
    -------
    (n_s, 3) float64 array, in the target's coordinates
    """
    markers = check_markers(markers, len(source.vertices), len(target_vertices))
    tree = point_tree(target_warped)
    target_normals = vertex_normals(target_warped, target_faces)
    marker_positions = target_vertices[markers[:, 1]]
    fitted = np.asarray(source_warped, dtype=np.float64)
    for closeness in schedule:
        nearest = facing_neighbours(tree, fitted, vertex_normals(fitted, source.faces),
                                    target_normals, FIT_CANDIDATES)
        matched = nearest >= 0
        nearest = nearest[matched]
        plane_normal = target_normals[nearest]
        offset = np.einsum("ij,ij->i", fitted[matched] - target_warped[nearest], plane_normal)
        projected = fitted[matched] - offset[:, None] * plane_normal
        fitted = source.solve(
            np.concatenate([markers[:, 0], np.flatnonzero(matched)]),
            np.concatenate([marker_positions, projected]),
            np.concatenate([np.full(len(markers), float(weight)), np.full(matched.sum(), closeness)]),
        )
    return fitted


def facing_neighbours(tree: cKDTree, points: np.ndarray, normals: np.ndarray,
                      tree_normals: np.ndarray, k: int) -> np.ndarray:
    """The nearest tree point whose normal is less than 90 degrees from each point's,
    among its k nearest.

    Most points are settled by their two nearest: the nearest faces them and
    the second is farther. Only the others ask for k (0.4-0.6 s instead of
    0.9-1.1 s for half a million points at k = 8); the answer is the one of
    asking every point for k.

    Parameters
    ----------
    tree : cKDTree of the tree points
    points, normals : (n, 3) float arrays
    tree_normals : (t, 3) float array, the normals of the tree's points
    k : int >= 1

    Returns
    -------
    (n,) int array of tree points; -1 where none of the k nearest faces the point
    """
    def first_facing(rows: np.ndarray, count: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        distance, candidates = tree.query(points[rows], k=count, workers=-1)
        distance, candidates = distance.reshape(len(rows), -1), candidates.reshape(len(rows), -1)
        facing = np.einsum("ij,ikj->ik", normals[rows], tree_normals[candidates]) > 0
        first = candidates[np.arange(len(rows)), np.argmax(facing, axis=1)]
        return np.where(facing.any(axis=1), first, -1), distance, candidates

    k = min(k, tree.n)
    everyone = np.arange(len(points))
    if k <= 2:
        return first_facing(everyone, k)[0]
    found, distance, candidates = first_facing(everyone, 2)
    # Settled: the nearest faces the point and is the only one at its distance (among
    # ties, the order of the k nearest decides).
    settled = (found == candidates[:, 0]) & (distance[:, 1] > distance[:, 0])
    unsettled = np.flatnonzero(~settled)
    if len(unsettled):
        found[unsettled] = first_facing(unsettled, k)[0]
    return found


def mean_edge_lengths(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Mean length of the edges at every vertex (each interior edge counted twice).

    Parameters
    ----------
    vertices : (n, 3) float array
    faces : (m, 3) int array

    Returns
    -------
    (n,) float array; 0 for vertices no face uses.
    """
    start, end = faces.ravel(), np.roll(faces, -1, axis=1).ravel()
    length = np.linalg.norm(vertices[start] - vertices[end], axis=1)
    n = len(vertices)
    total = np.bincount(start, length, n) + np.bincount(end, length, n)
    count = np.bincount(start, minlength=n) + np.bincount(end, minlength=n)
    return np.divide(total, count, out=np.zeros(n), where=count > 0)


def crowded_marker_pairs(
    source_vertices: np.ndarray,
    source_faces: np.ndarray,
    target_vertices: np.ndarray,
    target_faces: np.ndarray,
    markers: np.ndarray,
) -> list[tuple[int, int, str, float, float]]:
    """Marker pairs crowded on one mesh but spread out on the other.

    Two markers are crowded on a mesh when they lie within ``CROWDED_EDGES``
    edge lengths of each other there (the mean edge length at their two
    vertices, so the test follows the local resolution); the pair is reported
    when, measured in each mesh's bounding-box diagonal, it is more than
    ``CROWDED_SPREAD`` times farther apart on the other mesh. Rows that repeat
    a pair exactly are harmless and not reported.

    Parameters
    ----------
    source_vertices : (n_s, 3) float array
    source_faces : (m_s, 3) int array
    target_vertices : (n_t, 3) float array
    target_faces : (m_t, 3) int array
    markers : (q, 2) int array, rows (source vertex, target vertex)

    Returns
    -------
    list of (first row, second row, mesh where crowded ("source" or "target"),
    distance there in edge lengths, spread factor on the other mesh)
    """
    meshes = {"source": (source_vertices, source_faces, markers[:, 0]),
              "target": (target_vertices, target_faces, markers[:, 1])}
    relative = {}
    pairs = {}
    for side, (vertices, faces, ids) in meshes.items():
        points = vertices[ids]
        edges = mean_edge_lengths(vertices, faces)[ids]
        # Candidates: every pair within the largest crowding distance of the mesh.
        near = point_tree(points).query_pairs(CROWDED_EDGES * float(edges.max(initial=0.0)),
                                              output_type="ndarray")
        distance = np.linalg.norm(points[near[:, 0]] - points[near[:, 1]], axis=1)
        unit = 0.5 * (edges[near[:, 0]] + edges[near[:, 1]])
        crowded = distance < CROWDED_EDGES * unit
        pairs[side] = (near[crowded], distance[crowded] / np.maximum(unit[crowded], 1e-300))
        relative[side] = (points, bounding_box_diagonal(vertices))
    found = []
    for side, other in (("source", "target"), ("target", "source")):
        near, in_edges = pairs[side]
        points, diagonal = relative[side]
        other_points, other_diagonal = relative[other]
        here = np.linalg.norm(points[near[:, 0]] - points[near[:, 1]], axis=1) / diagonal
        there = np.linalg.norm(other_points[near[:, 0]] - other_points[near[:, 1]], axis=1)
        there = there / other_diagonal
        with np.errstate(divide="ignore", invalid="ignore"):
            spread = there / here
        # 0 / 0: the same pair twice, a duplicate row, not a conflict.
        flagged = (there > 0) & (spread > CROWDED_SPREAD)
        for (a, b), edges, factor in zip(near[flagged], in_edges[flagged], spread[flagged]):
            found.append((int(a), int(b), side, float(edges), float(factor)))
    return sorted(found)


def collapse_ratios(source_warped: np.ndarray, source_faces: np.ndarray,
                    target_warped: np.ndarray, target_vertices: np.ndarray,
                    target_faces: np.ndarray) -> dict[str, float]:
    """Surface area of each warped mesh over the target's (section 3.1.2).

    Parameters
    ----------
    source_warped : (n_s, 3) float array
    source_faces : (m_s, 3) int array
    target_warped : (n_t, 3) float array
    target_vertices : (n_t, 3) float array, the target before the warp
    target_faces : (m_t, 3) int array

    Returns
    -------
    {"source": float, "target": float}; near 1 for a warp that kept the
    target's size, well below it for meshes shrunk to sheets and threads.
    """
    area = face_areas(target_vertices, target_faces).sum()
    if area <= 0:
        return {"source": 1.0, "target": 1.0}
    return {"source": float(face_areas(source_warped, source_faces).sum() / area),
            "target": float(face_areas(target_warped, target_faces).sum() / area)}


def warp_warnings(source_vertices: np.ndarray, source_faces: np.ndarray,
                  target_vertices: np.ndarray, target_faces: np.ndarray, markers: np.ndarray,
                  source_warped: np.ndarray, target_warped: np.ndarray) -> list[str]:
    """What a user should hear about a warp: crowded markers, collapsed meshes.

    Parameters
    ----------
    source_vertices, source_faces, target_vertices, target_faces : the meshes before
        the warp, (n, 3) float and (m, 3) int arrays
    markers : (q, 2) int array, rows (source vertex, target vertex)
    source_warped : (n_s, 3) float array, target_warped : (n_t, 3) float array

    Returns
    -------
    list of str, empty for a sound warp
    """
    messages = []
    crowded = crowded_marker_pairs(source_vertices, source_faces, target_vertices,
                                   target_faces, markers)
    if crowded:
        shown = "; ".join(
            f"markers {a} and {b} ({side} vertices {markers[a, column]} and "
            f"{markers[b, column]}: {edges:.1f} edge lengths apart, {factor:.0f}x farther "
            "on the other mesh)"
            for a, b, side, edges, factor in crowded[:5]
            for column in [0 if side == "source" else 1]
        )
        more = f" and {len(crowded) - 5} more" if len(crowded) > 5 else ""
        messages.append(f"{len(crowded)} marker pair(s) crowded on one mesh but spread "
                        f"out on the other: {shown}{more}; the warp must tear the faces "
                        "between them: check the pairs, or drop one of each")
    ratios = collapse_ratios(source_warped, source_faces, target_warped, target_vertices,
                             target_faces)
    for side, ratio in ratios.items():
        if not COLLAPSED_AREA <= ratio <= 1 / COLLAPSED_AREA:
            how = "collapsed" if ratio < 1 else "blew up"
            messages.append(f"the warped {side} {how}: its surface area is {ratio:.2f} times "
                            "the target's (thin sheets and threads match faces poorly); add "
                            "markers, e.g. at the ends of limbs, ears and tail")
    return messages
