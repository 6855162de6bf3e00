"""Per-face deformation gradients of an animation (Sumner & Popovic 2004).

The gradient D of a face maps its rest-pose frame to its deformed frame. A
triangle has only two edges, so a fourth vertex is added along the normal,
scaled by the inverse square root of the normal's length so that it moves
like the edges do:

    v4 = v1 + (e1 x e2) / sqrt(|e1 x e2|),    D = [e1' e2' e3'] [e1 e2 e3]^-1

where e3 = v4 - v1. D is what the paper's Eq. 1 compares between faces and
what Eqs. 5-6 blend and transfer.
"""

from __future__ import annotations

import numpy as np

from animsynth.nodes.mesh import face_cross_products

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
    v0 = vertices[..., faces[:, 0], :]
    e1 = vertices[..., faces[:, 1], :] - v0
    e2 = vertices[..., faces[:, 2], :] - v0
    cross = np.cross(e1, e2)
    length = np.linalg.norm(cross, axis=-1, keepdims=True)
    e3 = np.divide(cross, np.sqrt(length), out=np.zeros_like(cross), where=length > 0)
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
    doubled_area = np.linalg.norm(face_cross_products(vertices, faces), axis=-1)
    largest = doubled_area.max(initial=0.0)
    return doubled_area <= DEGENERATE_AREA_RATIO * largest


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
    (k, m, 3, 3) float array; the identity for degenerate rest faces, which
    have no frame to invert.
    """
    rest = face_frames(reference, faces)
    degenerate = degenerate_faces(reference, faces)
    rest[degenerate] = np.eye(3)
    rest_inverse = np.linalg.inv(rest)
    gradients = face_frames(frames, faces) @ rest_inverse
    gradients[:, degenerate] = np.eye(3)
    return gradients
