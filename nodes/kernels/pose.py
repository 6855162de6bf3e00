"""Pose modification: per-face rotations R of Eq. 6 (paper section 3.2.4).

The user rotates a selected (stiff) part of the target about an axis, given
in world coordinates or in the coordinates of the view they look through.
The selected faces get the whole rotation; the flexible faces around the
part get it in proportion to their blending weight, i.e. SLERP from the
identity; all other faces none. The rotations enter the transfer as the
right factor of M R (the rest pose is rotated, then deformed by M), and one
edited frame is re-solved with the transfer's existing factorization.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from animsynth.nodes.kernels.errors import InvalidInput
from animsynth.nodes.kernels.rotations import (
    axis_angle_quaternions,
    matrices_from_quaternions,
)

if TYPE_CHECKING:  # transfer imports this module for posed_gradients
    from animsynth.nodes.kernels.transfer import DeformationTransfer

# How far from orthonormal (max entry of V^T V - I, |det V - 1|) a view
# rotation may be before it is rejected as not a rotation.
_VIEW_TOLERANCE = 1e-6
# Turned faces multiplied at a time: a frame's 30,000 faces of a pose edit's part
# took 6.7 ms at once (the copy of the frame included), 4.2 ms so.
_CACHED_FACES = 8192


def pose_rotations(
    weights: np.ndarray,
    axis: np.ndarray,
    angle: float,
    view_rotation: np.ndarray | None = None,
) -> np.ndarray:
    """Per-face rotations of one pose edit.

    Face f is rotated by ``weights[f] * angle`` about ``axis``, which is SLERP
    from the identity to the full rotation with parameter ``weights[f]`` (for
    |angle| <= pi; beyond, the rotation keeps turning the way it was asked to
    instead of taking the shorter arc).

    Parameters
    ----------
    weights : (m,) float array in [0, 1]; 1 on the selected part, the blending
        weights (Eq. 5) on flexible faces, 0 elsewhere
    axis : (3,) float array, nonzero; in world coordinates, or in view
        coordinates when ``view_rotation`` is given
    angle : float, radians, right-hand rule about ``axis``
    view_rotation : (3, 3) float array, optional
        the view's orientation as a view-to-world rotation: its columns are
        the view's x (right), y (up) and z (towards the viewer) axes in world
        coordinates. For a world-to-camera matrix pass its transpose.

    Returns
    -------
    (m, 4) float64 array, unit quaternions w-x-y-z.

    Raises
    ------
    InvalidInput
        weights outside [0, 1] or not one per face, a zero axis, a view
        matrix that is not a rotation.
    """
    weights = np.asarray(weights, dtype=np.float64)
    if weights.ndim != 1 or not np.all((weights >= 0) & (weights <= 1)):
        raise InvalidInput("pose weights must be one value in [0, 1] per face, shape (m,)")
    axis = np.asarray(axis, dtype=np.float64)
    if axis.shape != (3,):
        raise InvalidInput(f"pose axis has shape {axis.shape}, expected (3,)")
    if view_rotation is not None:
        view = np.asarray(view_rotation, dtype=np.float64)
        if (
            view.shape != (3, 3)
            or np.abs(view.T @ view - np.eye(3)).max() > _VIEW_TOLERANCE
            or abs(np.linalg.det(view) - 1.0) > _VIEW_TOLERANCE
        ):
            raise InvalidInput(
                "pose view_rotation must be a 3x3 rotation (orthonormal, det +1), "
                "view-to-world"
            )
        axis = view @ axis
    if not np.any(axis):
        raise InvalidInput("pose axis is zero; give a direction to rotate about")
    # Most faces do not move (weight 0): they keep the identity, and only the
    # part and its band are converted, a few milliseconds at 85k faces.
    rotations = np.zeros(weights.shape + (4,))
    rotations[:, 0] = 1.0
    moving = np.flatnonzero(weights > 0)
    rotations[moving] = axis_angle_quaternions(axis, weights[moving] * angle)  # one axis, broadcast
    return rotations


def posed_gradients(gradients: np.ndarray, rotations: np.ndarray, in_place: bool = False,
                    turned: np.ndarray | None = None) -> np.ndarray:
    """The product M R of Eq. 6 for every face (and frame).

    Parameters
    ----------
    gradients : (..., m, 3, 3) float array, M
    rotations : (m, 4) float array, R as unit quaternions w-x-y-z
    in_place : bool, write the product into ``gradients`` (a float64 array of the
        caller's own, such as frames just taken out of an animation) instead of a copy
    turned : (t,) int array, :func:`turned_faces` of ``rotations``, where the caller
        has them (a solve in batches, which also needs :func:`posed_moved_faces`)

    Returns
    -------
    (..., m, 3, 3) float64 array, ``gradients`` itself when ``in_place``.

    Raises
    ------
    InvalidInput
        a face count that differs between gradients and rotations.
    """
    gradients = np.asarray(gradients, dtype=np.float64)
    rotations = np.asarray(rotations, dtype=np.float64)
    if rotations.shape != (gradients.shape[-3], 4):
        raise InvalidInput(
            f"pose rotations have shape {rotations.shape}, expected "
            f"({gradients.shape[-3]}, 4) to match the gradients' faces"
        )
    # Only faces that turn are multiplied; a pose edit turns a part, not the mesh.
    # A block of them at a time, gathered, multiplied and stored while in cache.
    turned = turned_faces(rotations) if turned is None else turned
    posed = gradients if in_place else gradients.copy()
    for start in range(0, len(turned), _CACHED_FACES):
        faces = turned[start:start + _CACHED_FACES]
        posed[..., faces, :, :] = gradients[..., faces, :, :] @ matrices_from_quaternions(
            rotations[faces])
    return posed


def turned_faces(rotations: np.ndarray) -> np.ndarray:
    """The faces a pose edit turns: (m, 4) quaternions -> (t,) sorted int ids of those
    that are not the identity."""
    w, x, y, z = np.asarray(rotations).T
    # Four column compares: a reduction over rows of four is ten times slower.
    return np.flatnonzero((w != 1.0) | (x != 0.0) | (y != 0.0) | (z != 0.0))


def posed_moved_faces(moved: np.ndarray | None, turned: np.ndarray,
                      n_faces: int) -> np.ndarray | None:
    """The faces of :func:`posed_gradients` not at rest: those of the gradients
    (``moved``, (p,) sorted int or None for any) and those the pose turns (``turned``,
    (t,) int from :func:`turned_faces`), among ``n_faces``."""
    if moved is None:
        return None
    faces = np.zeros(n_faces, dtype=bool)
    faces[moved] = True
    faces[turned] = True
    return np.flatnonzero(faces)


def solve_posed_frame(
    solver: DeformationTransfer,
    gradients: np.ndarray,
    rotations: np.ndarray,
    anchor_positions: np.ndarray | None = None,
) -> np.ndarray:
    """Re-solve one frame after a pose edit, reusing the solver's factorization.

    Parameters
    ----------
    solver : DeformationTransfer, factored for the target and its anchors
    gradients : (m, 3, 3) float array, the frame's synthesized gradients M
    rotations : (m, 4) float array, pose rotations R (:func:`pose_rotations`)
    anchor_positions : (a, 3) float array, optional; default the anchors'
        reference positions

    Returns
    -------
    (n, 3) float64 array, the frame's vertex positions.
    """
    posed = posed_gradients(np.asarray(gradients)[None], rotations)
    return solver.solve(posed, anchor_positions)[0]
