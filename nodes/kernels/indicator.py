"""Marker indication (paper section 3.1.1): where the source animation bends.

Eq. 1 compares the deformation gradients of faces sharing an edge over all
frames,

    G_ij = max_{f = 1..k} ||D_fi - D_fj||_F^2,    {i, j} in U,

and the flexibility of face i is the mean of G_ij over its neighbours j.
Faces inside a rigidly moving part have equal gradients and flexibility
near 0; faces at joints, where neighbouring gradients differ, are high. The
paper shows it in colours from blue (stiff) to red (flexible) to tell the user
where markers matter, and section 3.2.1 thresholds it at gamma = 0.1, which
presumes a [0, 1] scale: see :func:`normalized_flexibility`.

Deformation gradients are dimensionless, so all of this is unchanged when
the animation is scaled.
"""

from __future__ import annotations

import numpy as np

from animsynth.nodes.kernels.errors import InvalidInput
from animsynth.nodes.kernels.mesh import face_adjacency

# The flexibility that maps to 1 is this percentile of the raw values, so that a
# handful of extreme faces (a degenerate sliver, a tearing frame) cannot squash
# everything else towards 0 as dividing by the maximum would.
NORMALIZATION_PERCENTILE = 99.0


def adjacent_gradient_differences(gradients: np.ndarray, adjacency: np.ndarray) -> np.ndarray:
    """G_ij of Eq. 1 for every pair of adjacent faces.

    Parameters
    ----------
    gradients : (k, m, 3, 3) float array, per-frame deformation gradients
    adjacency : (p, 2) int array, adjacent face pairs (see ``mesh.face_adjacency``)

    Returns
    -------
    (p,) float64 array, the largest squared Frobenius difference over the frames.
    """
    if gradients.ndim != 4 or gradients.shape[2:] != (3, 3):
        raise InvalidInput(f"gradients have shape {gradients.shape}, expected (k, m, 3, 3)")
    if len(gradients) == 0:
        raise InvalidInput("gradients have no frames: flexibility needs at least one")
    largest = np.zeros(len(adjacency))
    # One frame at a time: all frames at once would hold k * p * 9 differences.
    for frame in gradients:
        difference = frame[adjacency[:, 0]] - frame[adjacency[:, 1]]
        np.maximum(largest, np.einsum("pij,pij->p", difference, difference), out=largest)
    return largest


def face_flexibility(gradients: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Raw flexibility of every face: the mean of G_ij (Eq. 1) over its neighbours.

    Parameters
    ----------
    gradients : (k, m, 3, 3) float array, per-frame deformation gradients
    faces : (m, 3) int array

    Returns
    -------
    (m,) float64 array, >= 0; 0 for faces without neighbours.
    """
    if gradients.shape[1:2] != (len(faces),):
        raise InvalidInput(
            f"gradients are for {gradients.shape[1] if gradients.ndim > 1 else '?'} faces, "
            f"the mesh has {len(faces)}"
        )
    if not np.isfinite(gradients).all():
        raise InvalidInput("gradients contain NaN or Inf")
    adjacency = face_adjacency(faces)
    g = adjacent_gradient_differences(gradients, adjacency)
    total = np.bincount(adjacency.ravel(), weights=np.repeat(g, 2), minlength=len(faces))
    count = np.bincount(adjacency.ravel(), minlength=len(faces))
    return np.divide(total, count, out=np.zeros(len(faces)), where=count > 0)


def normalized_flexibility(
    raw: np.ndarray, percentile: float = NORMALIZATION_PERCENTILE
) -> np.ndarray:
    """Flexibility scaled to [0, 1].

    Divides by the given percentile of the raw values and clips at 1. A high
    percentile rather than the maximum keeps the scale, and so the meaning of
    the partition threshold gamma, stable when a few faces have extreme
    values. When that percentile is 0 (fewer than 1% of the faces bend) the
    maximum is used instead; an animation without any bending gives all 0.

    Parameters
    ----------
    raw : (m,) float array, >= 0, from :func:`face_flexibility`
    percentile : float in (0, 100]

    Returns
    -------
    (m,) float64 array in [0, 1]
    """
    if not 0 < percentile <= 100:
        raise InvalidInput(f"percentile {percentile} is not in (0, 100]")
    scale = float(np.percentile(raw, percentile)) if len(raw) else 0.0
    if scale <= 0:
        scale = float(raw.max(initial=0.0))
    if scale <= 0:
        return np.zeros(len(raw))
    return np.clip(raw / scale, 0.0, 1.0)


def flexibility(gradients: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """The indicator FaceField: normalized flexibility of every face (section 3.1.1).

    Parameters
    ----------
    gradients : (k, m, 3, 3) float array, per-frame deformation gradients
    faces : (m, 3) int array

    Returns
    -------
    (m,) float64 array in [0, 1]; 0 stiff, 1 flexible.
    """
    return normalized_flexibility(face_flexibility(gradients, faces))
