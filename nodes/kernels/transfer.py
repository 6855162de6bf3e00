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
fixed at its reference position in every frame (as in the paper, section 5;
but see root motion below).

Degenerate target faces (see :func:`~animsynth.nodes.kernels.gradients.degenerate_faces`)
get weight zero. Vertices that no other face uses are not determined by any
gradient; they keep their reference positions.

:class:`DeformationTransfer` factors L_ff once per target mesh and anchor set
(sparse Cholesky: MKL PARDISO where it is installed, cholespy elsewhere, see
:class:`~animsynth.nodes.kernels.linalg.BatchCholesky`); every frame is then
three right-hand sides and all frames are solved in one batch.

Two additions to the paper's solve:

- **Kept faces** (compounding that leaves the rest alone, Fig. 5):
  the least-squares solve spreads the mismatch of a layer's gradients over
  the whole mesh, so compounding a tail swing onto a stomp moves the body
  by 1% of the diagonal. :meth:`DeformationTransfer.solve_region` takes a
  base animation and the faces no layer touches (weight 0 in every layer),
  pins their vertices to the base's positions and solves Eq. 6 for the
  other vertices only: a system the size of the touched region, factored
  once per region (the last few are kept, so undoing a scribble refactors
  nothing). At Elephant size (84k faces) with one to four legs touched
  (15-30% of the faces) a region factors in 0.03-0.06 s against 0.4 s for
  the full system, and solves 48 frames in 0.14-0.24 s against 0.9 s.
- **Root motion** (section 5 names the fixed vertex as a limitation: a
  gallop stays where it is): :meth:`DeformationTransfer.solve_following`
  places the anchors so that the faces around each anchor move as their
  corresponding source faces do (:func:`root_targets`, scaled by the size
  ratio of the two meshes). Moving an anchor changes the solution linearly,
  so the placement is one small (a, a) solve per frame between two
  transfers; transferring an animation onto itself with it reproduces
  every frame, translation included.
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Callable, Sequence

import numpy as np
import scipy.sparse as sp

from animsynth.nodes.kernels.errors import InvalidInput
from animsynth.nodes.kernels.gradients import MovedGradients, degenerate_faces
from animsynth.nodes.kernels.linalg import BatchCholesky
from animsynth.nodes.kernels.mesh import (
    Animation,
    bounding_box_diagonal,
    check_mesh,
    face_areas,
    vertex_components,
)
from animsynth.nodes.kernels.parallel import threaded_blocks

# Distances to a component's centroid that agree to this many digits, relative
# to the component's size, count as ties when choosing default anchors.
_TIE_DIGITS = 9

# Factored regions a transfer keeps (solve_region): the last few scribbles, so
# that going back to one of them, as undo does, refactors nothing.
_REGIONS_KEPT = 4
# Right-hand sides per solve when the response to each anchor is computed.
_ANCHOR_BATCH = 64
# Up to this share of moved faces, right-hand sides are summed over the moved faces
# alone; beyond it the whole product is as fast.
_MOVED_SHARE = 0.5
# Frames from which the moved faces' operator pays for itself at its first use.
_MOVED_FRAMES = 4
# Frames of solved vertices put in place at a time, and the most runs of consecutive
# free vertices written run by run (beyond, one indexed assignment a frame is faster).
_WRITTEN_FRAMES = 4
_MOST_RUNS = 64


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


def ring_centroid_operator(vertices: np.ndarray, faces: np.ndarray,
                           anchors: np.ndarray) -> sp.csr_matrix:
    """Averaging over the ring of usable faces around each anchor.

    Row i of ``R @ C @ V``, with C the :func:`centroid_operator`, is the
    mean centroid of the faces that use anchor i: the point whose motion
    root motion carries (see :func:`root_targets`).

    Parameters
    ----------
    vertices : (n, 3) float array, rest pose (to leave degenerate faces out)
    faces : (m, 3) int array
    anchors : (a,) int array, distinct vertices that a usable face uses

    Returns
    -------
    (a, m) scipy.sparse.csr_matrix; rows sum to 1.
    """
    usable = ~degenerate_faces(vertices, faces)
    face_of, corner = np.nonzero(np.isin(faces, anchors) & usable[:, None])
    by_id = np.argsort(anchors)
    row = by_id[np.searchsorted(anchors[by_id], faces[face_of, corner])]
    size = np.bincount(row, minlength=len(anchors)).astype(np.float64)
    return sp.csr_matrix((1.0 / size[row], (row, face_of)), shape=(len(anchors), len(faces)))


def centroid_operator(n_vertices: int, faces: np.ndarray) -> sp.csr_matrix:
    """Face centroids as a linear map of the vertices: (m, n), 1/3 per corner."""
    m = len(faces)
    return sp.csr_matrix((np.full(3 * m, 1.0 / 3.0), (np.repeat(np.arange(m), 3),
                                                      faces.ravel())), shape=(m, n_vertices))


def _apply_to_frames(operator: sp.spmatrix, frames: np.ndarray) -> np.ndarray:
    """``operator @ frame`` for every frame: (r, n) on (k, n, 3) -> (k, r, 3)."""
    k, n, _ = frames.shape
    stacked = operator @ np.ascontiguousarray(frames.transpose(1, 0, 2)).reshape(n, 3 * k)
    return stacked.reshape(-1, k, 3).transpose(1, 0, 2)


def root_targets(target_vertices: np.ndarray, target_faces: np.ndarray, anchors: np.ndarray,
                 source_vertices: np.ndarray, source_faces: np.ndarray,
                 source_frames: np.ndarray,
                 correspondence: sp.spmatrix | None = None) -> np.ndarray:
    """Where the faces around each anchor should centre in every frame to carry root motion.

    The paper fixes one vertex through the whole sequence (section 5): the
    mesh changes pose but stays where it is. Here each anchor's ring of faces
    moves as the source faces that correspond to it (the rows of the
    correspondence, section 3.1.3) do, their displacement from the source's
    reference scaled by the ratio of the two bounding-box diagonals. Onto its
    own reference (identity correspondence) a ring moves exactly as it does
    in the source, so the transfer reproduces the translation too.

    Parameters
    ----------
    target_vertices : (n, 3) float array, target reference pose
    target_faces : (m, 3) int array
    anchors : (a,) int array, the transfer's anchors
    source_vertices : (n_s, 3) float array, source reference pose
    source_faces : (m_s, 3) int array
    source_frames : (k, n_s, 3) float array, the animation being transferred
    correspondence : (m, m_s) sparse matrix, optional; rows sum to 1
        (``correspondence`` node). Default the identity, for a source with
        the target's faces.

    Returns
    -------
    (k, a, 3) float64 array: the centroid each anchor's ring should have,
    in the target's coordinates.

    Raises
    ------
    InvalidInput
        a correspondence or source that does not fit the two meshes.
    """
    m, m_s = len(target_faces), len(source_faces)
    if correspondence is None:
        if m != m_s:
            raise InvalidInput(
                f"root motion: the source has {m_s} faces and the target {m}; give the "
                "correspondence between them (the correspondence node's output)")
        correspondence = sp.identity(m, format="csr")
    if correspondence.shape != (m, m_s):
        raise InvalidInput(f"root motion: the correspondence is {correspondence.shape}, "
                           f"expected (target faces, source faces) = ({m}, {m_s})")
    source_frames = np.asarray(source_frames, dtype=np.float64)
    if source_frames.ndim != 3 or source_frames.shape[1:] != np.shape(source_vertices):
        raise InvalidInput(f"root motion: source frames have shape {source_frames.shape}, "
                           f"expected (k, {len(source_vertices)}, 3)")
    rings = ring_centroid_operator(target_vertices, target_faces, anchors)
    own = rings @ centroid_operator(len(target_vertices), target_faces)
    followed = rings @ correspondence @ centroid_operator(len(source_vertices), source_faces)
    scale = bounding_box_diagonal(target_vertices) / bounding_box_diagonal(source_vertices)
    moved = _apply_to_frames(followed, source_frames) - followed @ source_vertices
    return own @ target_vertices + scale * moved


class _Factored:
    """One factored L_ff of Eq. 6 (free vertices) with what moves fixed vertices to its right.

    Parameters
    ----------
    laplacian : (n, n) sparse, L = G^T W G
    weighted_transpose : (n, 3 m) sparse, G^T W
    free, fixed : (f,) and (c,) int arrays, vertices solved for and held
    n_faces : int, m
    """

    def __init__(self, laplacian: sp.csr_matrix, weighted_transpose: sp.csr_matrix,
                 free: np.ndarray, fixed: np.ndarray, n_faces: int) -> None:
        self.free, self.fixed, self.n_faces = free, fixed, n_faces
        self.rhs_operator = _frame_layout(weighted_transpose[free], n_faces)
        self._by_column: sp.csc_matrix | None = None
        self._rest_rhs: np.ndarray | None = None
        # The last moved faces, their operators (compact and wide) and rest share.
        self._last_moved: tuple | None = None
        rows = laplacian[free]
        self.coupling = rows[:, fixed].tocsr()
        self._runs = _runs(free)
        # The free vertices next to a fixed one: the only right-hand sides it changes.
        self._coupled = np.flatnonzero(np.diff(self.coupling.indptr))
        self._coupled_rows = self.coupling[self._coupled]
        self.factor = BatchCholesky(rows[:, free])

    def solve(self, gradients: np.ndarray, fixed_positions: np.ndarray,
              moved: np.ndarray | None = None, only_moved: bool = False) -> np.ndarray:
        """Free vertices of every frame, coordinate by coordinate: (k, m, 3, 3) and
        (k, c, 3) -> (k, 3, f); :meth:`write` puts them in place.

        ``moved`` ((p,) int array, optional) lists the faces whose gradients
        may differ from the identity; the others must hold the identity. With
        ``only_moved``, ``gradients`` are those faces' alone, (k, p, 3, 3).
        """
        # Row 3 j + c of the right-hand sides is coordinate c of frame j, so that
        # all frames are one batch for the factor.
        k, free, c = len(gradients), len(self.free), len(self.fixed)
        rhs = self._gradient_sides(gradients, moved, only_moved).reshape(3 * k, free)
        held = fixed_positions.transpose(0, 2, 1).reshape(3 * k, c)
        rhs[:, self._coupled] -= (self._coupled_rows @ held.T).T
        return self.factor.solve_rows(rhs).reshape(k, 3, free)

    def write(self, frames: np.ndarray, solved: np.ndarray) -> None:
        """``frames[:, free] = solved`` for (k, n, 3) frames and (k, 3, f) from :meth:`solve`.

        Frame by frame on threads, and by runs of consecutive free vertices
        where there are few (every vertex but the anchors): 12 ms for the
        Elephant's 48 frames against 53 ms for one indexed, transposed
        assignment.
        """
        def write(block: slice) -> None:
            for j in range(len(frames))[block]:
                values = solved[j].T
                if self._runs is None:
                    frames[j, self.free] = values
                    continue
                for first, start, count in self._runs:
                    frames[j, first:first + count] = values[start:start + count]

        threaded_blocks(write, len(frames), _WRITTEN_FRAMES)

    def _gradient_sides(self, gradients: np.ndarray, moved: np.ndarray | None,
                        only_moved: bool = False) -> np.ndarray:
        """G^T W M^T of every frame, (k, m, 3, 3) -> (k, 3, f), frames shared over threads
        (sparse products release the GIL).

        With few moved faces the sum runs over them alone, plus the rest pose's
        share of the others (the identity's, the same in every frame); the
        operator reads a frame's matrices where they are stored, so nothing
        is gathered or copied. A NaN or Inf that counts shows in the sums, so
        those are checked.

        Raises
        ------
        InvalidInput
            gradients with NaN or Inf.
        """
        k, free = len(gradients), len(self.free)
        rhs = np.empty((k, 3, free))
        by_moved = None if moved is None else self._moved_operator(moved, k, only_moved)
        operator, rest = (self.rhs_operator, 0.0) if by_moved is None else by_moved

        def sides(block: slice) -> None:
            for j in range(k)[block]:
                np.add((operator @ gradients[j].reshape(-1)).reshape(3, free), rest, out=rhs[j])
                if not np.isfinite(rhs[j]).all():
                    raise InvalidInput("transfer: gradients contain NaN or Inf")

        threaded_blocks(sides, k, 1)
        return rhs

    def _moved_operator(self, moved: np.ndarray, k: int,
                        only_moved: bool = False) -> tuple[sp.csc_matrix, np.ndarray] | None:
        """The right-hand side operator of the moved faces and the rest pose's share of
        the other faces, (3, f), for a solve of ``k`` frames; None where the whole
        product is cheaper.

        The operator reads the moved faces' gradients alone, (3 f, 9 p), with
        ``only_moved``; else whole frames, (3 f, 9 m), its other columns empty.
        The whole product is cheaper with more than :data:`_MOVED_SHARE` of the
        faces moved, and for fewer than :data:`_MOVED_FRAMES` frames the first
        time a set of moved faces comes (making the operator costs about what it
        saves on one frame: the frame on screen after a scribble change). The
        operators of the last set are kept, so the second time it is made and
        reused (the steps of a pose drag move the same faces). Gradients of the
        moved faces alone always get theirs.
        """
        seen = self._last_moved is not None and np.array_equal(self._last_moved[0], moved)
        if not only_moved and not (seen and self._last_moved[1] is not None):
            if len(moved) > _MOVED_SHARE * self.n_faces:
                return None
            if not seen and k < _MOVED_FRAMES:
                self._last_moved = (moved.copy(), None, None, None)
                return None
        if not seen or self._last_moved[1] is None:
            if self._by_column is None:
                self._by_column = self.rhs_operator.tocsc()
            kept = self._by_column[:, (9 * moved[:, None] + np.arange(9)).ravel()]
            moved_rest = kept @ np.tile(np.eye(3).ravel(), len(moved))
            rest = self._rest() - moved_rest.reshape(3, len(self.free))
            self._last_moved = (moved.copy(), kept, rest, None)
        _, kept, rest, wide = self._last_moved
        if only_moved:
            return kept, rest
        if wide is None:
            # The kept columns' entries in place, every other column empty.
            counts = np.zeros(self._by_column.shape[1], dtype=np.int64)
            counts[(9 * moved[:, None] + np.arange(9)).ravel()] = np.diff(kept.indptr)
            wide = sp.csc_matrix((kept.data, kept.indices,
                                  np.concatenate([[0], np.cumsum(counts)])),
                                 shape=self._by_column.shape)
            self._last_moved = (self._last_moved[0], kept, rest, wide)
        return wide, rest

    def _rest(self) -> np.ndarray:
        """(3, f): G^T W of the identity on every face, the rest pose's right-hand side."""
        if self._rest_rhs is None:
            eye = np.broadcast_to(np.eye(3), (self.n_faces, 3, 3)).reshape(-1)
            self._rest_rhs = (self.rhs_operator @ eye).reshape(3, len(self.free))
        return self._rest_rhs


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
    factorizations : int, systems factored so far: 1, plus one per new region
        (:meth:`solve_region`)

    Raises
    ------
    InvalidInput
        unusable mesh, anchors out of range or repeated, or a connected
        component without an anchor.

    Examples
    --------
    A tetrahedron stretched to twice its height by its gradients, anchored at
    its first vertex:

    >>> vertices = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
    >>> faces = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    >>> solver = DeformationTransfer(vertices, faces, anchors=np.array([0]))
    >>> stretch = np.broadcast_to(np.diag([1.0, 1.0, 2.0]), (1, 4, 3, 3))
    >>> solver.solve(stretch)[0].round(6)  # (k, m, 3, 3) -> (k, n, 3)
    array([[0., 0., 0.],
           [1., 0., 0.],
           [0., 1., 0.],
           [0., 0., 2.]])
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
        self._weighted_transpose = (operator.T @ sp.diags(weights)).tocsr()
        self._laplacian = (self._weighted_transpose @ operator).tocsr()

        # Vertices some usable face uses: the ones Eq. 6 determines.
        self._used = np.zeros(n, dtype=bool)
        self._used[faces[usable].ravel()] = True
        self._unused = np.flatnonzero(~self._used)
        self._components = vertex_components(n, faces[usable])[1]
        self.reference = vertices
        self.faces = faces
        self.anchors = anchors
        self.n_faces = len(faces)
        self.factorizations = 0
        self._system = self._factored(np.flatnonzero(self._used & ~np.isin(np.arange(n), anchors)),
                                      anchors)
        self._regions: OrderedDict[bytes, _Factored] = OrderedDict()
        self._anchor_response: np.ndarray | None = None

    def _factored(self, free: np.ndarray, fixed: np.ndarray) -> _Factored:
        self.factorizations += 1
        return _Factored(self._laplacian, self._weighted_transpose, free, fixed, self.n_faces)

    def _checked_gradients(self, gradients: np.ndarray, moved: np.ndarray | None = None,
                           only_moved: bool = False) -> tuple[np.ndarray, np.ndarray | None]:
        """The gradients as float64 and the moved faces as ids (or None), their shapes
        checked (their values are, as they are read: :meth:`_Factored.solve`)."""
        gradients = np.asarray(gradients, dtype=np.float64)
        if moved is not None:
            moved = np.asarray(moved, dtype=np.int64)
            if moved.ndim != 1 or np.any((moved < 0) | (moved >= self.n_faces)):
                raise InvalidInput(f"transfer: moved faces must be face ids below {self.n_faces}")
        elif only_moved:
            raise InvalidInput("transfer: gradients of the moved faces alone need those faces")
        faces = len(moved) if only_moved else self.n_faces
        if gradients.ndim != 4 or gradients.shape[1:] != (faces, 3, 3):
            raise InvalidInput(
                f"transfer gradients have shape {gradients.shape}, expected "
                f"(k, {faces}, 3, 3) for the factored target"
            )
        return gradients, moved

    def solve(
        self, gradients: np.ndarray, anchor_positions: np.ndarray | None = None,
        moved: np.ndarray | None = None, only_moved: bool = False,
    ) -> np.ndarray:
        """Vertex positions whose gradients best match ``gradients`` (Eq. 6).

        Parameters
        ----------
        gradients : (k, m, 3, 3) float array, M_j R_j of Eq. 6 for every frame
        anchor_positions : (k, a, 3) or (a, 3) float array, optional
            where the anchors go in each frame (one (a, 3) array for all
            frames); default their reference positions.
        moved : (p,) int array, optional
            the faces whose gradients may differ from the identity (as
            :class:`~animsynth.nodes.kernels.gradients.PolarGradients` records
            them); every other face must hold the identity. Saves the others'
            share of the right-hand sides; default every face.
        only_moved : bool
            ``gradients`` are those of the ``moved`` faces alone, (k, p, 3, 3), as
            :class:`~animsynth.nodes.kernels.gradients.MovedGradients` stores them.

        Returns
        -------
        (k, n, 3) float64 array.

        Raises
        ------
        InvalidInput
            shapes that do not match the factored mesh, or non-finite values.
        """
        gradients, moved = self._checked_gradients(gradients, moved, only_moved)
        k = len(gradients)
        if anchor_positions is None:
            anchor_positions = self.reference[self.anchors]
        anchor_positions = np.broadcast_to(
            np.asarray(anchor_positions, dtype=np.float64), (k, len(self.anchors), 3)
        )
        if not np.isfinite(anchor_positions).all():
            raise InvalidInput("transfer: anchor positions contain NaN or Inf")
        solved = self._system.solve(gradients, anchor_positions, moved, only_moved)
        frames = np.empty((k,) + self.reference.shape)
        frames[:, self._unused] = self.reference[self._unused]
        frames[:, self.anchors] = anchor_positions
        self._system.write(frames, solved)
        return frames

    def solve_region(self, gradients: np.ndarray, base: np.ndarray,
                     kept_faces: np.ndarray, moved: np.ndarray | None = None) -> np.ndarray:
        """Eq. 6 for the vertices of touched faces only, the others held at a base animation.

        Compounding (3.2.2, Fig. 5) changes the gradients of the faces a layer
        touches; a solve over the whole mesh would move the untouched rest
        too, to spread the change's mismatch. Here the vertices of the kept
        faces (weight 0 in every layer) stay at ``base``'s positions exactly,
        and Eq. 6 is solved for the other vertices with those as boundary
        values. An anchor is held (at its base position) only in a
        connected component without any kept face. The region's system is
        factored the first time it is asked for; the last few are kept.

        Parameters
        ----------
        gradients : (k, m, 3, 3) float array, M_j R_j of Eq. 6
        base : (k, n, 3) float array, the base animation's frames (e.g. the
            transfer of the base's gradients alone)
        kept_faces : (m,) bool array, faces whose vertices follow ``base``
        moved : (p,) int array, optional, the faces not at rest (see :meth:`solve`)

        Returns
        -------
        (k, n, 3) float64 array; ``base`` on the kept faces' vertices and on
        vertices no usable face determines.

        Raises
        ------
        InvalidInput
            shapes that do not fit the factored mesh, or non-finite values.
        """
        gradients, moved = self._checked_gradients(gradients, moved)
        base = np.asarray(base, dtype=np.float64)
        kept_faces = np.asarray(kept_faces, dtype=bool)
        if base.shape != (len(gradients),) + self.reference.shape:
            raise InvalidInput(f"transfer: the base animation has shape {base.shape}, "
                               f"expected ({len(gradients)}, {len(self.reference)}, 3): "
                               "one frame per gradient frame over the target's vertices")
        if kept_faces.shape != (self.n_faces,):
            raise InvalidInput(f"transfer: kept faces have shape {kept_faces.shape}, "
                               f"expected ({self.n_faces},)")
        if not np.isfinite(base).all():
            raise InvalidInput("transfer: the base animation contains NaN or Inf")
        region = self._region(kept_faces)
        frames = base.copy()
        if len(region.free):
            region.write(frames, region.solve(gradients, base[:, region.fixed], moved))
        return frames

    def _region(self, kept_faces: np.ndarray) -> _Factored:
        """The factored system of the vertices that no kept face uses (cached)."""
        held = np.zeros(len(self.reference), dtype=bool)
        held[self.faces[kept_faces].ravel()] = True
        # A component with nothing held would only be fixed up to a translation.
        anchored = np.bincount(self._components[held & self._used],
                               minlength=self._components.max() + 1) > 0
        held[self.anchors[~anchored[self._components[self.anchors]]]] = True
        free = self._used & ~held
        if np.array_equal(free, np.isin(np.arange(len(free)), self._system.free)):
            return self._system  # nothing kept: the anchors hold, as in solve
        key = np.packbits(free).tobytes()
        if key not in self._regions:
            self._regions[key] = self._factored(np.flatnonzero(free), np.flatnonzero(held))
            if len(self._regions) > _REGIONS_KEPT:
                self._regions.popitem(last=False)
        self._regions.move_to_end(key)
        return self._regions[key]

    def solve_following(self, gradients: np.ndarray, ring_targets: np.ndarray,
                        moved: np.ndarray | None = None) -> np.ndarray:
        """Eq. 6 with the anchors placed so that the faces around them centre on targets.

        This carries root motion (:func:`root_targets`). The solution moves
        linearly with the anchors, X(p0 + P) = X(p0) + B P, so with the ring
        centroids C: C X = C X(p0) + (C B) P, and P follows from one (a, a)
        solve per frame; with one anchor per component C B is the identity
        (the component translates). The frames are then solved again with
        the anchors at p0 + P.

        Parameters
        ----------
        gradients : (k, m, 3, 3) float array, M_j R_j of Eq. 6
        ring_targets : (k, a, 3) float array, where each anchor's ring of
            faces should have its centroid
        moved : (p,) int array, optional, the faces not at rest (see :meth:`solve`)

        Returns
        -------
        (k, n, 3) float64 array.

        Raises
        ------
        InvalidInput
            shapes that do not fit, non-finite values, or anchors so placed
            that their rings cannot be moved independently.
        """
        gradients, moved = self._checked_gradients(gradients, moved)
        k, a = len(gradients), len(self.anchors)
        ring_targets = np.asarray(ring_targets, dtype=np.float64)
        if ring_targets.shape != (k, a, 3) or not np.isfinite(ring_targets).all():
            raise InvalidInput(f"transfer: root targets have shape {ring_targets.shape}, "
                               f"expected finite ({k}, {a}, 3)")
        rings = self._rings()
        still = self.solve(gradients, moved=moved)
        missing = (ring_targets - _apply_to_frames(rings, still)).transpose(1, 0, 2)
        try:
            shift = np.linalg.solve(self._response(rings), missing.reshape(a, 3 * k))
        except np.linalg.LinAlgError as error:
            raise InvalidInput("transfer: the anchors' rings do not move independently; "
                               "choose anchors farther apart for root motion") from error
        placed = self.reference[self.anchors] + shift.reshape(a, k, 3).transpose(1, 0, 2)
        return self.solve(gradients, placed, moved)

    def _rings(self) -> sp.csr_matrix:
        """(a, n): the centroid of each anchor's ring of faces."""
        return (ring_centroid_operator(self.reference, self.faces, self.anchors)
                @ centroid_operator(len(self.reference), self.faces)).tocsr()

    def _response(self, rings: sp.csr_matrix) -> np.ndarray:
        """(a, a) C B: how each anchor's ring centroid moves with each anchor (cached)."""
        if self._anchor_response is None:
            a, system = len(self.anchors), self._system
            response = rings[:, self.anchors].toarray()
            for first in range(0, a, _ANCHOR_BATCH):
                columns = slice(first, first + _ANCHOR_BATCH)
                moved = system.factor.solve_rows(-system.coupling[:, columns].T.toarray())
                response[:, columns] += rings[:, system.free] @ moved.T
            self._anchor_response = response
        return self._anchor_response


def _frame_layout(operator: sp.csr_matrix, n_faces: int) -> sp.csr_matrix:
    """G^T W rearranged to read the gradients' (m, 3, 3) storage order directly.

    ``operator`` maps stacked N_f^T (row 3 f + i, column c holding N_f[c, i])
    to the right-hand side of coordinate c. The result maps the flat frame,
    entry 9 f + 3 c + i = M_f[c, i], to all three coordinates at once, row
    c r' + r for unknown r of r': the same products without a transposed copy,
    each coordinate's right-hand side in one piece, as the factor solves them.

    Parameters
    ----------
    operator : (r, 3 m) sparse matrix
    n_faces : int, m

    Returns
    -------
    (3 r, 9 m) scipy.sparse.csr_matrix
    """
    operator = sp.csr_matrix(operator)
    operator.sum_duplicates()  # sorted column indices, which the mapping keeps sorted
    face, column = np.divmod(operator.indices, 3)
    nnz = operator.indptr[-1]
    indptr = np.concatenate([operator.indptr] + [operator.indptr[1:] + c * nnz for c in (1, 2)])
    # Each coordinate's rows are the operator's rows, reading that coordinate's entries.
    indices = np.concatenate([9 * face + 3 * c + column for c in range(3)])
    return sp.csr_matrix((np.tile(operator.data, 3), indices, indptr),
                         shape=(3 * operator.shape[0], 9 * n_faces))


def _runs(vertices: np.ndarray) -> list[tuple[int, int, int]] | None:
    """Runs of consecutive ids in sorted ``vertices`` ((f,) int array) as (first id,
    position in ``vertices``, length); None where there are more than :data:`_MOST_RUNS`."""
    starts = np.concatenate([[0], np.flatnonzero(np.diff(vertices) != 1) + 1])
    if len(vertices) == 0 or len(starts) > _MOST_RUNS:
        return None if len(vertices) else []
    lengths = np.diff(np.append(starts, len(vertices)))
    return [(int(vertices[s]), int(s), int(n)) for s, n in zip(starts, lengths)]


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


# Frames solved per batch: large enough to amortize the solve, small enough to
# report progress on long animations.
FRAMES_PER_BATCH = 16

Solve = Callable[..., np.ndarray]


def frame_solver(system: DeformationTransfer, n_frames: int, base: Animation | None = None,
                 layer_weights: Sequence[np.ndarray] = (), source: Animation | None = None,
                 correspondence: sp.spmatrix | None = None, root_motion: bool = False,
                 warn: Callable[[str], None] | None = None) -> Solve:
    """How the transfer node solves its frames, from what is connected to it.

    - nothing more: :meth:`DeformationTransfer.solve`, the anchors at rest;
    - ``layer_weights`` (and ``base``): :meth:`DeformationTransfer.solve_region`,
      the faces whose weight is 0 in every layer kept at the base's positions,
      or at rest without a base (layers laid over the rest pose);
    - ``root_motion`` with ``source`` (and a ``correspondence`` unless the
      source has the target's faces): :meth:`DeformationTransfer.solve_following`
      with :func:`root_targets`.

    Parameters
    ----------
    system : DeformationTransfer
    n_frames : int, frames of the gradients
    base : Animation, optional, over the target's vertices
    layer_weights : sequence of (m,) float arrays, the layers' blending weights
    source : Animation, optional, the animation being transferred
    correspondence : (m, m_s) sparse matrix, optional
    root_motion : bool
    warn : callable(str), optional

    Returns
    -------
    callable(gradients (j, m, 3, 3), frame ids (j,), moved=None, only_moved=False) ->
    (j, n, 3) frames; ``moved``, the faces not at rest, and ``only_moved``, gradients
    of those faces alone, (j, p, 3, 3) (see :meth:`DeformationTransfer.solve`).

    Raises
    ------
    InvalidInput
        inputs that do not fit together (a base without weights or with root
        motion, root motion without a source, mismatched meshes or frames).
    """
    if root_motion and source is None:
        raise InvalidInput("transfer: root_motion needs the animation being transferred; "
                           "connect it to the transfer's 'source' input")
    if source is not None and not root_motion and warn is not None:
        warn("transfer: the 'source' input is connected but root_motion is off; the anchors "
             "stay at their reference positions")
    if base is not None or len(layer_weights):
        return _with_rest(system, _region_solver(system, n_frames, base, layer_weights,
                                                 root_motion, warn))
    if not root_motion:
        return lambda batch, ids, moved=None, only_moved=False: system.solve(
            batch, moved=moved, only_moved=only_moved)
    if source.n_frames != n_frames:
        raise InvalidInput(f"transfer: root motion reads the source frame for frame, but the "
                           f"source has {source.n_frames} frames and the gradients {n_frames}")
    targets = root_targets(system.reference, system.faces, system.anchors,
                           source.reference.vertices, source.reference.faces, source.frames,
                           correspondence)
    return _with_rest(system, lambda batch, ids, moved=None: system.solve_following(
        batch, targets[ids], moved))


def _with_rest(system: DeformationTransfer, solve: Solve) -> Solve:
    """``solve`` taking the moved faces' gradients alone too (``only_moved``), made whole."""
    def whole(batch: np.ndarray, ids: np.ndarray, moved: np.ndarray | None = None,
              only_moved: bool = False) -> np.ndarray:
        if only_moved:
            batch = MovedGradients(batch, moved, system.n_faces).matrices
        return solve(batch, ids, moved)

    return whole


def _region_solver(system: DeformationTransfer, n_frames: int, base: Animation | None,
                   layer_weights: Sequence[np.ndarray], root_motion: bool,
                   warn: Callable[[str], None] | None) -> Solve:
    """:func:`frame_solver` with layer weights: checks, then solve_region over the base
    animation, or over the rest pose when there is none."""
    if root_motion:
        raise InvalidInput("transfer: with a base animation the kept faces follow the base; "
                           "give the base its root motion (transfer it with root_motion) "
                           "instead of this transfer")
    if not len(layer_weights):
        raise InvalidInput("transfer: a base animation needs the layers' blending weights "
                           "(the 'weights' input) to know which faces keep it")
    if base is not None and base.reference.vertices.shape != system.reference.shape:
        raise InvalidInput(f"transfer: the base animation has {base.reference.n_vertices} "
                           f"vertices, the target {len(system.reference)}")
    weights = [np.asarray(w, dtype=np.float64) for w in layer_weights]
    if any(w.shape != (system.n_faces,) for w in weights):
        raise InvalidInput(f"transfer: layer weights must have one value per target face, "
                           f"({system.n_faces},); got {[w.shape for w in weights]}")
    kept = np.logical_and.reduce([w == 0 for w in weights])
    frames = system.reference[None] if base is None else base.frames
    if warn is not None and base is not None and base.n_frames < n_frames:
        warn(f"transfer: the base animation has {base.n_frames} frames, fewer than the "
             f"gradients' {n_frames}: its last frame is held for frames "
             f"{base.n_frames}-{n_frames - 1}")
    if warn is not None and not kept.any():
        warn("transfer: every face has a nonzero weight in some layer, so no face keeps the "
             "base animation's positions")
    last = len(frames) - 1
    return lambda batch, ids, moved=None: system.solve_region(
        batch, frames[np.minimum(ids, last)], kept, moved)
