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
has a marker, and are factored once (:class:`~animsynth.nodes.mesh.SPDSolver`).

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

from animsynth.graph import In, Node, Out, Param, register, types
from animsynth.nodes.errors import InvalidInput
from animsynth.nodes.gradients import degenerate_faces
from animsynth.nodes.mesh import (
    Mesh,
    SPDSolver,
    bounding_box_diagonal,
    check_mesh,
    point_tree,
    vertex_normals,
)

MARKER_WEIGHT = 1e4

# Closest-point weights of the surface fit, one solve each, on unit-diagonal
# meshes: a gentle start lets the markers and the smoothness settle the shape
# before the fit pulls hard (as in Sumner & Popovic's correspondence phase).
FIT_SCHEDULE = (1.0, 3.0, 10.0, 30.0, 100.0, 300.0, 1000.0)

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

    L is built on the mesh scaled to a unit bounding-box diagonal; the
    positions, and the result, are measured in ``unit`` (so w means the same
    for meshes of any size).

    Vertices that no usable face references have no Laplacian row or column;
    unless constrained they would make the system singular, so they keep
    their own position (scaled by ``unit`` over the mesh's diagonal). A
    connected part of the mesh without any constraint has no defined
    position at all and is rejected.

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
    check_mesh(vertices, faces)
    diagonal = bounding_box_diagonal(vertices)
    if diagonal <= 0:
        raise InvalidInput("mesh has a zero bounding box: all vertices coincide")
    unit = diagonal if unit is None else float(unit)
    if not (np.isfinite(unit) and unit > 0):
        raise InvalidInput(f"unit length {unit} must be positive and finite")
    positions = np.asarray(positions, dtype=np.float64)
    if not np.isfinite(positions).all():
        raise InvalidInput("marker positions contain NaN or Inf")
    n = len(vertices)
    weight = np.broadcast_to(np.asarray(weight, dtype=np.float64), (len(constrained),))
    laplacian = mean_value_laplacian(vertices / diagonal, faces)
    pull = np.bincount(constrained, weights=weight, minlength=n)
    # Rows and columns of L are non-empty for exactly the vertices of usable faces.
    connected = np.diff(laplacian.indptr) > 0
    isolated = ~connected & (pull == 0)
    _reject_unconstrained_parts(laplacian, connected, pull > 0)

    matrix = (laplacian.T @ laplacian + sp.diags(pull + isolated)).tocsc()
    rhs = np.zeros((n, 3))
    np.add.at(rhs, constrained, weight[:, None] * positions / unit)
    rhs[isolated] = vertices[isolated] / diagonal
    return SPDSolver(matrix).solve(rhs) * unit


def _reject_unconstrained_parts(
    laplacian: sp.csr_matrix, connected: np.ndarray, held: np.ndarray
) -> None:
    n_parts, part = connected_components(laplacian, directed=False)
    held_parts = np.bincount(part[held], minlength=n_parts) > 0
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
    refine: bool = False,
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
    source = least_squares_mesh(source_vertices, source_faces, markers[:, 0], positions, weight, unit)
    target = least_squares_mesh(target_vertices, target_faces, markers[:, 1], positions, weight, unit)
    if refine:
        source = fit_to_surface(
            source_vertices, source_faces, source, target_vertices, target_faces, target, markers,
            weight=weight,
        )
    return source, target


def fit_to_surface(
    source_vertices: np.ndarray,
    source_faces: np.ndarray,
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
    neighbour are left free. c grows over ``schedule``. With 17 horse-camel
    markers this brings the transfer error from about 2.3% to 1.8% of the
    camel's diagonal.

    Parameters
    ----------
    source_vertices : (n_s, 3) float array, the source mesh (its Laplacian)
    source_faces : (m_s, 3) int array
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
    markers = check_markers(markers, len(source_vertices), len(target_vertices))
    unit = bounding_box_diagonal(target_vertices)
    tree = point_tree(target_warped)
    target_normals = vertex_normals(target_warped, target_faces)
    n = len(source_vertices)
    marker_positions = target_vertices[markers[:, 1]]
    fitted = np.asarray(source_warped, dtype=np.float64)
    for closeness in schedule:
        normals = vertex_normals(fitted, source_faces)
        _, candidates = tree.query(fitted, k=min(FIT_CANDIDATES, len(target_warped)))
        candidates = candidates.reshape(n, -1)
        facing = np.einsum("ij,ikj->ik", normals, target_normals[candidates]) > 0
        matched = facing.any(axis=1)
        nearest = candidates[np.arange(n), np.argmax(facing, axis=1)][matched]
        plane_normal = target_normals[nearest]
        offset = np.einsum("ij,ij->i", fitted[matched] - target_warped[nearest], plane_normal)
        projected = fitted[matched] - offset[:, None] * plane_normal
        fitted = least_squares_mesh(
            source_vertices,
            source_faces,
            np.concatenate([markers[:, 0], np.flatnonzero(matched)]),
            np.concatenate([marker_positions, projected]),
            np.concatenate([np.full(len(markers), float(weight)), np.full(matched.sum(), closeness)]),
            unit,
        )
    return fitted


@register
class Warp(Node):
    """Least squares meshes of source and target pinned at the target markers (3.1.2)."""

    type_id = "warp"
    inputs = {"source": In(types.Mesh), "target": In(types.Mesh),
              "markers": In(types.Markers, doc="(source vertex, target vertex) pairs")}
    outputs = {"source": Out(types.Mesh, doc="the source warped toward the target's shape"),
               "target": Out(types.Mesh, doc="the target warped the same way")}
    params = {
        "weight": Param("float", MARKER_WEIGHT, range=(1e-6, 1e12),
                        doc="w of Eq. 2, on meshes scaled to a unit diagonal"),
        "refine": Param("bool", False, doc="fit the warped source to the warped target's "
                        "surface (iterated closest points; helps with few markers)"),
    }

    def compute(self, ctx, source, target, markers, weight, refine):
        source_warped, target_warped = warp_meshes(source.vertices, source.faces, target.vertices,
                                                   target.faces, markers, weight, refine)
        return {"source": Mesh(source_warped, source.faces),
                "target": Mesh(target_warped, target.faces)}
