"""Per-face deformation gradients of an animation (Sumner & Popovic 2004).

The gradient D of a face maps its rest-pose frame to its deformed frame. A
triangle has only two edges, so a fourth vertex is added along the normal,
scaled by the inverse square root of the normal's length so that it moves
like the edges do:

    v4 = v1 + (e1 x e2) / sqrt(|e1 x e2|),    D = [e1' e2' e3'] [e1 e2 e3]^-1

where e3 = v4 - v1. D is what the paper's Eq. 1 compares between faces and
what Eqs. 5-6 blend and transfer.

:class:`PolarGradients` keeps the gradients of an animation together with
their polar decompositions D = R S (section 3.2.2), computed once per source
animation so that every change of blending weights reuses them.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from animsynth.nodes.kernels.errors import InvalidInput
from animsynth.nodes.kernels.mesh import face_areas
from animsynth.nodes.kernels.rotations import polar_decomposition, polar_rotations, polar_stretches

# Relative to the largest face, a face whose doubled area is below this is
# treated as degenerate: its frame cannot be inverted meaningfully.
DEGENERATE_AREA_RATIO = 1e-12


def face_frames(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Edge frames [e1 e2 e3] of every face, with Sumner's fourth vertex.

    Parameters
    ----------
    vertices : (..., n, 3) float array, one or several frames
    faces : (m, 3) int array

    Returns
    -------
    (..., m, 3, 3) float array; column j is edge e_{j+1}.
    """
    v0 = np.take(vertices, faces[:, 0], axis=-2)
    e1 = np.take(vertices, faces[:, 1], axis=-2) - v0
    e2 = np.take(vertices, faces[:, 2], axis=-2) - v0
    cross = np.cross(e1, e2)
    root_length = np.sqrt(np.sqrt(np.einsum("...i,...i->...", cross, cross)))[..., None]
    e3 = np.divide(cross, root_length, out=np.zeros_like(cross), where=root_length > 0)
    return np.stack([e1, e2, e3], axis=-1)


def degenerate_faces(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Faces too small, relative to the mesh, to have a deformation gradient.

    Parameters
    ----------
    vertices : (n, 3) float array
    faces : (m, 3) int array

    Returns
    -------
    (m,) bool array
    """
    areas = face_areas(vertices, faces)
    return areas <= DEGENERATE_AREA_RATIO * areas.max(initial=0.0)


def deformation_gradients(
    reference: np.ndarray, faces: np.ndarray, frames: np.ndarray
) -> np.ndarray:
    """Deformation gradient of every face in every frame.

    Parameters
    ----------
    reference : (n, 3) float array, rest pose
    faces : (m, 3) int array
    frames : (k, n, 3) float array, deformed poses over the same connectivity

    Returns
    -------
    (k, m, 3, 3) float64 array; the identity for degenerate rest faces, which
    have no frame to invert.

    Raises
    ------
    InvalidInput
        frames whose shape does not match the reference.
    """
    frames = np.asarray(frames, dtype=np.float64)
    if frames.ndim != 3 or frames.shape[1:] != np.shape(reference):
        raise InvalidInput(
            f"frames have shape {frames.shape}, expected (k, {len(reference)}, 3) "
            "to match the reference mesh"
        )
    rest = face_frames(np.asarray(reference, dtype=np.float64), faces)
    degenerate = degenerate_faces(reference, faces)
    rest[degenerate] = np.eye(3)
    rest_inverse = np.linalg.inv(rest)
    gradients = np.empty((len(frames), len(faces), 3, 3))
    # One frame at a time: its temporaries fit in cache and are reused, where
    # temporaries for all frames at once are k times larger and about three
    # times slower in total.
    for frame, out in zip(frames, gradients, strict=True):
        np.matmul(face_frames(frame, faces), rest_inverse, out=out)
    gradients[:, degenerate] = np.eye(3)
    return gradients


@dataclass(frozen=True, eq=False)
class PolarGradients:
    """Deformation gradients D, with the rotations of their polar decompositions D = R S.

    Attributes
    ----------
    matrices : (k, m, 3, 3) float64 array, D
    rotations : (k, m, 4) float64 array of unit quaternions w-x-y-z (R), or None
        when not decomposed (then :meth:`polar_at` decomposes the faces it is
        asked for)
    moved : (j,) int64 array, sorted, or None
        faces whose gradient may differ from the identity in some frame;
        every other face holds the identity in every frame. A layer scribbled
        on part of a target leaves most of it at rest (82% of the Elephant's
        faces in the bench's scribble), and the transfer skips those faces'
        share of its right-hand sides. None: any face may move.

    Only D and R are stored: S = R^T D costs one small product where it is
    needed (the faces being interpolated), and leaving it out saves 40% of
    the memory of a (k, m) field, hundreds of megabytes at the paper's sizes.
    D is kept so that faces which need no interpolation pass through bit for
    bit and the transfer needs no recomposition.
    """

    matrices: np.ndarray
    rotations: np.ndarray | None = None
    moved: np.ndarray | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "matrices", np.asarray(self.matrices, dtype=np.float64))
        if self.rotations is not None:
            object.__setattr__(self, "rotations", np.asarray(self.rotations, dtype=np.float64))
        k_m = self.matrices.shape[:-2]
        if (self.matrices.ndim != 4 or self.matrices.shape[-2:] != (3, 3)
                or (self.rotations is not None and self.rotations.shape != k_m + (4,))):
            rotations = None if self.rotations is None else self.rotations.shape
            raise InvalidInput(
                f"polar gradients have shapes matrices {self.matrices.shape}, rotations "
                f"{rotations}; expected (k, m, 3, 3) and (k, m, 4)"
            )
        if self.moved is not None:
            object.__setattr__(self, "moved", _checked_moved(self.moved, k_m[1]))

    @classmethod
    def from_matrices(cls, matrices: np.ndarray) -> PolarGradients:
        """Decompose gradients (k, m, 3, 3) once; see :func:`polar_decomposition`."""
        return cls(matrices, polar_rotations(matrices))

    @classmethod
    def identity(cls, n_frames: int, n_faces: int) -> PolarGradients:
        """The rest pose: identity gradients, as read-only broadcast views (no memory)."""
        eye = np.broadcast_to(np.eye(3), (n_frames, n_faces, 3, 3))
        unit = np.broadcast_to(np.array([1.0, 0.0, 0.0, 0.0]), (n_frames, n_faces, 4))
        return cls(eye, unit, np.empty(0, dtype=np.int64))

    @property
    def n_frames(self) -> int:
        return int(self.matrices.shape[0])

    @property
    def n_faces(self) -> int:
        return int(self.matrices.shape[1])

    def polar_at(self, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Polar factors of the given faces in every frame.

        Parameters
        ----------
        faces : (j,) int array

        Returns
        -------
        rotations : (k, j, 4) float64 array, unit quaternions
        stretches : (k, j, 3, 3) float64 array, symmetric
        """
        uniform = self.is_uniform()
        # One matrix everywhere (the rest pose): decompose it once and broadcast.
        picked = (slice(0, 1), slice(0, 1)) if uniform else (slice(None), faces)
        matrices = self.matrices[picked]
        if self.rotations is None:
            rotations, stretches = polar_decomposition(matrices)
        else:
            rotations = self.rotations[picked]
            stretches = polar_stretches(matrices, rotations)
        if uniform:
            shape = (self.n_frames, len(faces))
            return (np.broadcast_to(rotations, shape + (4,)),
                    np.broadcast_to(stretches, shape + (3, 3)))
        return rotations, stretches

    def is_rest_pose(self) -> bool:
        """Whether these are the rest pose's identity gradients (:meth:`identity`, or any
        broadcast view of the identity)."""
        return self.is_uniform() and bool(np.array_equal(self.matrices[0, 0], np.eye(3))) if \
            self.n_frames and self.n_faces else False

    def is_uniform(self) -> bool:
        """Whether every face in every frame holds one matrix, as a broadcast view does
        (:meth:`identity`); an array that merely holds equal values is not detected."""
        return self.matrices.strides[:2] == (0, 0) and (
            self.rotations is None or self.rotations.strides[:2] == (0, 0))

    def take_faces(self, indices: np.ndarray) -> PolarGradients:
        """The faces at ``indices`` ((j,) int array), in that order, every frame."""
        rotations = None if self.rotations is None else self.rotations[:, indices]
        moved = None if self.moved is None else np.flatnonzero(np.isin(indices, self.moved))
        return PolarGradients(self.matrices[:, indices], rotations, moved)

    def take_frames(self, indices: np.ndarray) -> PolarGradients:
        """The frames at ``indices`` ((j,) int array), e.g. a layer's time mapping."""
        rotations = None if self.rotations is None else self.rotations[indices]
        return PolarGradients(self.matrices[indices], rotations, self.moved)


def _checked_moved(moved: np.ndarray, n_faces: int) -> np.ndarray:
    """Moved faces as a (j,) int64 array, checked to be sorted, distinct face ids."""
    moved = np.asarray(moved, dtype=np.int64)
    if moved.ndim != 1 or (len(moved) and (moved[0] < 0 or moved[-1] >= n_faces
                                           or np.any(np.diff(moved) <= 0))):
        raise InvalidInput(f"polar gradients: moved faces must be sorted, distinct face ids "
                           f"below {n_faces}")
    return moved


@dataclass(frozen=True, eq=False)
class MovedGradients:
    """Gradients that hold the identity outside their moved faces, storing only those.

    A layer blended over the rest pose changes only the faces its weights
    reach (a third of the Elephant's at the bench's scribble); the identity
    of all the others was 200 of the 290 MB of a blend at Elephant size,
    written and hashed at every scribble change. This field keeps the moved
    faces' matrices alone, and reads as a :class:`PolarGradients` without
    rotations: :attr:`matrices` makes the whole (k, m, 3, 3) array the first
    time it is read (and keeps it, unseen by the memory cache's sizes), so
    the kernels that can work from the moved faces read
    :attr:`moved_matrices` instead (the transfer), and :meth:`take_frames`
    stays compact (a pose edit's frame).

    Attributes
    ----------
    moved_matrices : (k, p, 3, 3) float64 array, D of the moved faces
    moved : (p,) int64 array, sorted, distinct face ids
    n_faces : int, m
    """

    moved_matrices: np.ndarray
    moved: np.ndarray
    n_faces: int

    rotations = None  # not decomposed; see PolarGradients.polar_at

    def __post_init__(self) -> None:
        object.__setattr__(self, "moved_matrices",
                           np.asarray(self.moved_matrices, dtype=np.float64))
        object.__setattr__(self, "moved", _checked_moved(self.moved, self.n_faces))
        shape = self.moved_matrices.shape
        if len(shape) != 4 or shape[1:] != (len(self.moved), 3, 3):
            raise InvalidInput(f"moved gradients have shape {shape}, expected "
                               f"(k, {len(self.moved)}, 3, 3): one matrix per moved face")

    @property
    def n_frames(self) -> int:
        return int(self.moved_matrices.shape[0])

    @functools.cached_property
    def matrices(self) -> np.ndarray:
        """(k, m, 3, 3) float64 array, D of every face (the identity where not moved),
        made on the first read and kept."""
        return self._whole_matrices()

    def full(self) -> PolarGradients:
        """The same field as a :class:`PolarGradients` (every face stored), made anew and
        not kept here."""
        return PolarGradients(self._whole_matrices(), moved=self.moved)

    def _whole_matrices(self) -> np.ndarray:
        matrices = np.empty((self.n_frames, self.n_faces, 3, 3))
        matrices[:] = np.eye(3)
        matrices[:, self.moved] = self.moved_matrices
        return matrices

    def polar_at(self, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """See :meth:`PolarGradients.polar_at`."""
        return self.full().polar_at(faces)

    def is_rest_pose(self) -> bool:
        """Whether no face moves."""
        return len(self.moved) == 0

    def is_uniform(self) -> bool:
        """Never detected, as for a :class:`PolarGradients` holding equal values."""
        return False

    def take_faces(self, indices: np.ndarray) -> PolarGradients:
        """See :meth:`PolarGradients.take_faces`."""
        return self.full().take_faces(indices)

    def take_frames(self, indices: np.ndarray) -> MovedGradients:
        """The frames at ``indices`` ((j,) int array), still compact."""
        return MovedGradients(self.moved_matrices[indices], self.moved, self.n_faces)


def whole(gradients: PolarGradients | MovedGradients) -> PolarGradients:
    """Gradients with every face stored: :class:`MovedGradients` made whole (for the
    caller, not kept on the cached value), any other as it is."""
    return gradients.full() if isinstance(gradients, MovedGradients) else gradients
