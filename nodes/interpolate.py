"""Blending and compounding per-face deformation gradients (paper section 3.2.2).

Linear combinations of gradients shrink rotating faces, so gradients are
interpolated in their polar factors D = R S: the rotations by quaternion
SLERP (shorter arc), the symmetric stretches linearly, and the two results
multiplied back. The factors come in a :class:`PolarGradients`, decomposed
once per source animation upstream; a change of weights reruns only what
is here.

- :func:`blend_gradients`: weight 0 keeps the base, weight 1 takes the layer,
  weights in between interpolate the two ("well-blended" animations).
- :func:`compound_gradients`: the layer's gradient is interpolated with the
  identity by the weight and multiplied onto the base's ("compounded"
  animations, the paper's Figures 5 and 10).

Faces whose weight is exactly 0 or 1 are not interpolated: their inputs are
passed on bit for bit.
"""

from __future__ import annotations

import numpy as np
from animsynth.nodes.errors import InvalidInput
from animsynth.nodes.gradients import PolarGradients
from animsynth.nodes.rotations import matrices_from_quaternions, slerp

_IDENTITY_QUATERNION = np.array([1.0, 0.0, 0.0, 0.0])

# Both kernels work one frame at a time: at the paper's sizes the temporaries
# of all frames at once are hundreds of megabytes each, and several times
# slower to fill than the cache-sized ones of a single frame.


def _interpolated_polar(
    start_rotations: np.ndarray,
    start_stretches: np.ndarray,
    end_rotations: np.ndarray,
    end_stretches: np.ndarray,
    t: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """SLERP of (p, 4) rotations and lerp of (p, 3, 3) stretches by t (p,)."""
    rotations = slerp(start_rotations, end_rotations, t)
    stretches = (1.0 - t)[:, None, None] * start_stretches + t[:, None, None] * end_stretches
    return rotations, stretches


def _check_weights(weights: np.ndarray, n_faces: int) -> np.ndarray:
    weights = np.asarray(weights, dtype=np.float64)
    if weights.shape != (n_faces,):
        raise InvalidInput(
            f"blending weights have shape {weights.shape}, expected ({n_faces},): one per face"
        )
    if not np.all((weights >= 0) & (weights <= 1)):
        bad = int(np.flatnonzero(~((weights >= 0) & (weights <= 1)))[0])
        raise InvalidInput(
            f"blending weight of face {bad} is {weights[bad]}; weights must lie in [0, 1]"
        )
    return weights


def _check_same_shape(base_shape: tuple, layer_shape: tuple) -> None:
    if base_shape != layer_shape:
        raise InvalidInput(
            f"base gradients are (frames, faces) = {base_shape} but the layer's are "
            f"{layer_shape}; map the layer to the base's frames and faces first"
        )


def blend_gradients(
    base: PolarGradients, layer: PolarGradients, weights: np.ndarray
) -> PolarGradients:
    """Interpolate two gradient fields face by face (section 3.2.2).

    For weight w: R = slerp(R_base, R_layer, w), S = (1 - w) S_base + w S_layer,
    D = R S. The result carries its own factors, so it can be blended again
    without another polar decomposition.

    Parameters
    ----------
    base : PolarGradients, (k, m) gradients where the weight is 0
    layer : PolarGradients, (k, m) gradients where the weight is 1
    weights : (m,) float array in [0, 1], the same for every frame (Eq. 5)

    Returns
    -------
    PolarGradients, (k, m); faces with weight exactly 0 (1) hold the base's
    (layer's) arrays unchanged.

    Raises
    ------
    InvalidInput
        mismatched frame or face counts, weights of the wrong shape or outside [0, 1].
    """
    _check_same_shape(base.matrices.shape[:2], layer.matrices.shape[:2])
    weights = _check_weights(weights, base.n_faces)
    full = np.flatnonzero(weights == 1)
    mixed = np.flatnonzero((weights > 0) & (weights < 1))
    t = weights[mixed]
    matrices = np.array(base.matrices)
    rotations = np.array(base.rotations)
    stretches = np.array(base.stretches)
    for j in range(base.n_frames):
        matrices[j, full] = layer.matrices[j, full]
        rotations[j, full] = layer.rotations[j, full]
        stretches[j, full] = layer.stretches[j, full]
        q, s = _interpolated_polar(
            base.rotations[j, mixed],
            base.stretches[j, mixed],
            layer.rotations[j, mixed],
            layer.stretches[j, mixed],
            t,
        )
        rotations[j, mixed] = q
        stretches[j, mixed] = s
        matrices[j, mixed] = matrices_from_quaternions(q) @ s
    return PolarGradients(matrices, rotations, stretches)


def compound_gradients(
    base: np.ndarray, layer: PolarGradients, weights: np.ndarray
) -> np.ndarray:
    """Multiply a layer's gradients, weighted against the identity, onto a base.

    D = D_base L_w with L_w = slerp(I, R_layer, w) ((1 - w) I + w S_layer).
    The layer acts first, in the rest frame, and the base carries it along:
    the order of Eq. 6's M R, so that a local motion (a wing beat) rides on
    the base's global one (a body turning), and a rest-shape change (a morph)
    is animated by the base (Fig. 10).

    Parameters
    ----------
    base : (k, m, 3, 3) float array, base gradients (the identity for the rest pose)
    layer : PolarGradients, (k, m)
    weights : (m,) float array in [0, 1]

    Returns
    -------
    (k, m, 3, 3) float64 array; the base unchanged where the weight is 0,
    D_base D_layer where it is 1. Decompose it
    (:meth:`PolarGradients.from_matrices`) to blend over it.

    Raises
    ------
    InvalidInput
        mismatched frame or face counts, weights of the wrong shape or outside [0, 1].
    """
    base = np.asarray(base, dtype=np.float64)
    _check_same_shape(base.shape[:2], layer.matrices.shape[:2])
    weights = _check_weights(weights, layer.n_faces)
    full = np.flatnonzero(weights == 1)
    mixed = np.flatnonzero((weights > 0) & (weights < 1))
    t = weights[mixed]
    result = np.array(base)
    for j in range(layer.n_frames):
        result[j, full] = base[j, full] @ layer.matrices[j, full]
        q, s = _interpolated_polar(
            _IDENTITY_QUATERNION, np.eye(3), layer.rotations[j, mixed], layer.stretches[j, mixed], t
        )
        result[j, mixed] = base[j, mixed] @ (matrices_from_quaternions(q) @ s)
    return result
