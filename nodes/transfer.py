"""Deformation transfer: target vertices from per-face deformation gradients.

The paper's Eq. 6 (section 3.2.3, after Sumner & Popovic [23]) asks for the
vertex positions whose per-face gradients N_j are closest to the synthesized
ones, M_j R_j. This module solves it in the vertex-only form: the gradient of
face f is the linear function of its three vertices

    N_f = [v1 - v0, v2 - v0] E_f^+,    E_f^+ = (E_f^T E_f)^-1 E_f^T,

with E_f the (3, 2) matrix of rest edges, so that stacking N_f^T over faces
gives a sparse operator G (3 m, n) with G V = N^T. Sumner's fourth vertex
only adds a term along the normal that no vertex position can change, so the
minimizer is the same with 3 times fewer unknowns. The energy

    sum_f area_f |G_f V - M_f^T|^2

has normal equations L V = G^T W M^T with L = G^T W G, the cotangent
Laplacian. L is singular (translations), so the gauge is fixed by **hard**
anchors: anchor vertices are removed from the unknowns and moved to the right
hand side (L_ff V_f = b_f - L_fa V_a), which keeps the system SPD and puts
anchors exactly where they are asked to be. Every connected component needs
an anchor; by default it is the vertex nearest the component's centroid,
fixed at its reference position in every frame (as in the paper, section 5).

Degenerate target faces (see :func:`~animsynth.nodes.gradients.degenerate_faces`)
get weight zero. Vertices that no other face uses are not determined by any
gradient; they keep their reference positions.

:class:`DeformationTransfer` factors L_ff once per target mesh and anchor set
(sparse Cholesky, cholespy); every frame is then three right-hand sides and
all frames are solved in one batch.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from cholespy import CholeskySolverD, MatrixType
from scipy.sparse.csgraph import connected_components

from animsynth.graph import In, Node, Out, Param, register, types
from animsynth.nodes.errors import InvalidInput
from animsynth.nodes.gradients import degenerate_faces
from animsynth.nodes.mesh import Animation, Mesh, check_mesh, face_areas
from animsynth.nodes.pose import posed_gradients

# Distances to a component's centroid that agree to this many digits, relative
# to the component's size, count as ties when choosing default anchors.
_TIE_DIGITS = 9


def gradient_operator(vertices: np.ndarray, faces: np.ndarray) -> sp.csr_matrix:
    """The vertex-only deformation-gradient operator G of a rest mesh.

    Row 3 f + i of ``G @ V`` is column i of the gradient of face f that
    deforms ``vertices`` into ``V`` (in-plane part, Sumner's fourth vertex
    dropped): ``(G @ V)[3 f + i, c] = N_f[c, i]``.

    Parameters
    ----------
    vertices : (n, 3) float array, rest pose
    faces : (m, 3) int array

    Returns
    -------
    (3 m, n) scipy.sparse.csr_matrix of float64; zero rows for degenerate faces.
    """
    v0 = vertices[faces[:, 0]]
    e1 = vertices[faces[:, 1]] - v0
    e2 = vertices[faces[:, 2]] - v0
    a = np.einsum("mi,mi->m", e1, e1)
    b = np.einsum("mi,mi->m", e1, e2)
    c = np.einsum("mi,mi->m", e2, e2)
    # det(E^T E) = |e1 x e2|^2; (E^T E)^-1 E^T in closed form.
    det = a * c - b * b
    usable = ~degenerate_faces(vertices, faces)
    inv_det = np.divide(1.0, det, out=np.zeros_like(det), where=usable)[:, None]
    p1 = (c[:, None] * e1 - b[:, None] * e2) * inv_det
    p2 = (a[:, None] * e2 - b[:, None] * e1) * inv_det
    coefficients = np.stack([-(p1 + p2), p1, p2], axis=1)  # (m, corner, i)
    m = len(faces)
    rows = 3 * np.arange(m)[:, None, None] + np.arange(3)[None, None, :]
    rows = np.broadcast_to(rows, (m, 3, 3))
    cols = np.broadcast_to(faces[:, :, None], (m, 3, 3))
    return sp.csr_matrix(
        (coefficients.ravel(), (rows.ravel(), cols.ravel())), shape=(3 * m, len(vertices))
    )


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


def default_anchors(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """One anchor per connected component: its vertex nearest its centroid.

    Components are those of the non-degenerate faces (the ones transfer uses).

    Parameters
    ----------
    vertices : (n, 3) float array
    faces : (m, 3) int array

    Returns
    -------
    (c,) int64 array, one vertex id per component, in component order.
    """
    count, labels = vertex_components(len(vertices), faces[~degenerate_faces(vertices, faces)])
    used = np.flatnonzero(labels >= 0)
    label = labels[used]
    sizes = np.bincount(label, minlength=count)[:, None]
    centroids = np.stack(
        [np.bincount(label, weights=vertices[used, c], minlength=count) for c in range(3)],
        axis=1,
    ) / sizes
    distance = np.linalg.norm(vertices[used] - centroids[label], axis=1)
    # Symmetric meshes have many vertices equally near the centroid; rounding
    # the distance relative to the component's size makes such ties exact, so
    # they go to the lowest vertex id whatever the mesh's units.
    extent = np.zeros(count)
    np.maximum.at(extent, label, distance)
    relative = np.round(distance / np.where(extent > 0, extent, 1.0)[label], _TIE_DIGITS)
    order = np.lexsort((used, relative, label))
    first = np.flatnonzero(np.diff(label[order], prepend=-1))
    return used[order[first]].astype(np.int64)


class DeformationTransfer:
    """Eq. 6 factored for one target mesh and anchor set; solves any frames.

    Parameters
    ----------
    vertices : (n, 3) float array, the target's reference pose
    faces : (m, 3) int array
    anchors : (a,) int array, optional
        vertex ids fixed in every frame (hard constraints). At least one must
        lie in every connected component. Default :func:`default_anchors`.

    Attributes
    ----------
    anchors : (a,) int64 array
    reference : (n, 3) float64 array
    faces : (m, 3) int64 array

    Raises
    ------
    InvalidInput
        unusable mesh, anchors out of range or repeated, or a connected
        component without an anchor.

    Examples
    --------
    >>> solver = DeformationTransfer(target_vertices, target_faces)
    >>> frames = solver.solve(gradients)  # (k, m, 3, 3) -> (k, n, 3)
    """

    def __init__(
        self, vertices: np.ndarray, faces: np.ndarray, anchors: np.ndarray | None = None
    ) -> None:
        vertices = np.asarray(vertices, dtype=np.float64)
        faces = np.asarray(faces, dtype=np.int64)
        check_mesh(vertices, faces, "transfer target")
        n = len(vertices)
        usable = ~degenerate_faces(vertices, faces)
        anchors = default_anchors(vertices, faces) if anchors is None else anchors
        anchors = np.asarray(anchors, dtype=np.int64).reshape(-1)
        _check_anchors(anchors, n, faces[usable])

        weights = np.repeat(np.where(usable, face_areas(vertices, faces), 0.0), 3)
        operator = gradient_operator(vertices, faces)
        weighted_transpose = (operator.T @ sp.diags(weights)).tocsr()
        laplacian = (weighted_transpose @ operator).tocsr()

        determined = np.zeros(n, dtype=bool)
        determined[faces[usable].ravel()] = True
        determined[anchors] = False
        free = np.flatnonzero(determined)
        self.reference = vertices
        self.faces = faces
        self.anchors = anchors
        self.n_faces = len(faces)
        self._free = free
        self._rhs_operator = _frame_layout(weighted_transpose[free], len(faces))
        self._anchor_coupling = laplacian[free][:, anchors].tocsr()
        system = laplacian[free][:, free].tocsc()
        self._factor = CholeskySolverD(
            len(free),
            system.indptr.astype(np.int32),
            system.indices.astype(np.int32),
            system.data,
            MatrixType.CSC,
        )

    def solve(
        self, gradients: np.ndarray, anchor_positions: np.ndarray | None = None
    ) -> np.ndarray:
        """Vertex positions whose gradients best match ``gradients`` (Eq. 6).

        Parameters
        ----------
        gradients : (k, m, 3, 3) float array, M_j R_j of Eq. 6 for every frame
        anchor_positions : (k, a, 3) or (a, 3) float array, optional
            where the anchors go in each frame (one (a, 3) array for all
            frames); default their reference positions.

        Returns
        -------
        (k, n, 3) float64 array.

        Raises
        ------
        InvalidInput
            shapes that do not match the factored mesh, or non-finite values.
        """
        gradients = np.asarray(gradients, dtype=np.float64)
        if gradients.ndim != 4 or gradients.shape[1:] != (self.n_faces, 3, 3):
            raise InvalidInput(
                f"transfer gradients have shape {gradients.shape}, expected "
                f"(k, {self.n_faces}, 3, 3) for the factored target"
            )
        k = len(gradients)
        a = len(self.anchors)
        if anchor_positions is None:
            anchor_positions = self.reference[self.anchors]
        anchor_positions = np.broadcast_to(
            np.asarray(anchor_positions, dtype=np.float64), (k, a, 3)
        )
        if not (np.isfinite(gradients).all() and np.isfinite(anchor_positions).all()):
            raise InvalidInput("transfer: gradients or anchor positions contain NaN or Inf")

        # Column 3 j + c of the right-hand sides is coordinate c of frame j, so
        # that all frames are one batch for the factor. The operator reads a
        # frame's matrices as they are stored, so no frame is copied.
        free = len(self._free)
        rhs = np.empty((free, k, 3))
        for j, frame in enumerate(gradients):
            rhs[:, j] = (self._rhs_operator @ frame.reshape(-1)).reshape(free, 3)
        anchored = anchor_positions.transpose(1, 0, 2).reshape(a, 3 * k)
        rhs = rhs.reshape(free, 3 * k) - self._anchor_coupling @ anchored
        solution = np.zeros_like(rhs)
        self._factor.solve(rhs, solution)

        frames = np.broadcast_to(self.reference, (k,) + self.reference.shape).copy()
        frames[:, self._free] = solution.reshape(free, k, 3).transpose(1, 0, 2)
        frames[:, self.anchors] = anchor_positions
        return frames


def _frame_layout(operator: sp.csr_matrix, n_faces: int) -> sp.csr_matrix:
    """G^T W rearranged to read the gradients' (m, 3, 3) storage order directly.

    ``operator`` maps stacked N_f^T (row 3 f + i, column c holding N_f[c, i])
    to the right-hand side of coordinate c. The result maps the flat frame,
    entry 9 f + 3 c + i = M_f[c, i], to all three coordinates at once, row
    3 r + c for unknown r: the same products without a transposed copy.

    Parameters
    ----------
    operator : (r, 3 m) sparse matrix
    n_faces : int, m

    Returns
    -------
    (3 r, 9 m) scipy.sparse.csr_matrix
    """
    entries = operator.tocoo()
    face, column = np.divmod(entries.col, 3)
    rows = np.concatenate([3 * entries.row + c for c in range(3)])
    cols = np.concatenate([9 * face + 3 * c + column for c in range(3)])
    return sp.csr_matrix((np.tile(entries.data, 3), (rows, cols)),
                         shape=(3 * operator.shape[0], 9 * n_faces))


def _check_anchors(anchors: np.ndarray, n_vertices: int, usable_faces: np.ndarray) -> None:
    """Raise InvalidInput unless the anchors fix the gauge of every component."""
    if len(anchors) == 0:
        raise InvalidInput("transfer: no anchor vertices; at least one per connected component")
    if anchors.min() < 0 or anchors.max() >= n_vertices:
        bad = anchors[(anchors < 0) | (anchors >= n_vertices)][0]
        raise InvalidInput(
            f"transfer: anchor vertex {int(bad)} out of range for {n_vertices} vertices"
        )
    if len(np.unique(anchors)) != len(anchors):
        raise InvalidInput("transfer: anchor vertex ids are repeated; give each once")
    count, labels = vertex_components(n_vertices, usable_faces)
    unanchored = np.setdiff1d(np.arange(count), labels[anchors])
    if len(unanchored):
        example = int(np.flatnonzero(labels == unanchored[0])[0])
        raise InvalidInput(
            f"transfer: {len(unanchored)} of {count} connected components have no anchor "
            f"(e.g. the one containing vertex {example}); anchor a vertex in each, or "
            "omit anchors to use one per component"
        )


@register
class TransferSystem(Node):
    """Eq. 6's system for one target mesh and anchor set, factored once for every frame."""

    type_id = "transfer_system"
    inputs = {"mesh": In(types.Mesh, doc="the target's reference pose")}
    outputs = {"system": Out(types.Solver, memory_only=True, doc="the factored Eq. 6")}
    params = {"anchors": Param("list", [], items="int", doc="vertices fixed at their rest "
                               "position; default one per connected component, at its centre")}

    def compute(self, ctx, mesh, anchors):
        return DeformationTransfer(mesh.vertices, mesh.faces, anchors or None)


# Frames solved per batch: large enough to amortize the solve, small enough to
# report progress on long animations.
FRAMES_PER_BATCH = 16


@register
class Transfer(Node):
    """Deformation transfer (3.2.3, Eq. 6): the target animation from synthesized gradients."""

    type_id = "transfer"
    inputs = {"system": In(types.Solver, doc="from transfer_system"),
              "gradients": In(types.Gradients, doc="synthesized target gradients M"),
              "rotations": In(types.Rotations, optional=True, doc="pose edits R (pose node)")}
    outputs = {"animation": Out(types.Animation)}
    params = {"fps": Param("float", 24.0, range=(1e-3, 1e4), doc="frames per second"),
              "frames": Param("list", None, items="int", doc="solve only these frames (e.g. "
                              "the one on screen during a pose edit); default all")}

    def compute(self, ctx, system, gradients, rotations, fps, frames):
        chosen = np.arange(gradients.n_frames) if frames is None else np.asarray(frames, int)
        if chosen.size == 0 or chosen.min() < 0 or chosen.max() >= gradients.n_frames:
            raise InvalidInput(f"frames {frames} are not among the {gradients.n_frames} frames "
                               "of the gradients")
        every_frame = frames is None
        solved = []
        for first in range(0, len(chosen), FRAMES_PER_BATCH):
            # A run of all frames is sliced, not indexed: a view, where a copy
            # of the batch would cost as much memory traffic as solving it.
            batch = (gradients.matrices[first:first + FRAMES_PER_BATCH] if every_frame
                     else gradients.matrices[chosen[first:first + FRAMES_PER_BATCH]])
            if rotations is not None:
                batch = posed_gradients(batch, rotations)
            solved.append(system.solve(batch))
            ctx.progress(first + len(batch), len(chosen), "frames solved")
        return Animation(Mesh(system.reference, system.faces), np.concatenate(solved), fps)
