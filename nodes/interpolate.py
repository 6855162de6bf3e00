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

from animsynth.graph import In, Node, Out, Param, register, types
from animsynth.nodes.errors import InvalidInput
from animsynth.nodes.gradients import PolarGradients
from animsynth.nodes.mesh import check_memory
from animsynth.nodes.rotations import matrices_from_quaternions, slerp


def _interpolated(start_rotations: np.ndarray, start_stretches: np.ndarray,
                  end_rotations: np.ndarray, end_stretches: np.ndarray,
                  t: np.ndarray) -> np.ndarray:
    """R S from SLERP of rotations (k, p, 4) and lerp of stretches (k, p, 3, 3) by t (p,)."""
    rotations = slerp(start_rotations, end_rotations, np.broadcast_to(t, start_rotations.shape[:-1]))
    stretches = (1.0 - t)[:, None, None] * start_stretches + t[:, None, None] * end_stretches
    return matrices_from_quaternions(rotations) @ stretches


def _output_matrices(base: PolarGradients) -> np.ndarray:
    """A writable C-ordered copy of the base's matrices, to be overwritten where a layer applies.

    The order is asked for because the base may be the rest pose's broadcast
    identity, whose plain copy keeps a layout that is not C-contiguous; such
    an array is copied again by everything that reads it flat (hashing, the
    transfer), 0.3 s a scribble change at Elephant size.
    """
    return np.array(base.matrices, order="C")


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
    D = R S. Only faces of fractional weight are decomposed and interpolated.

    Parameters
    ----------
    base : PolarGradients, (k, m) gradients where the weight is 0
    layer : PolarGradients, (k, m) gradients where the weight is 1
    weights : (m,) float array in [0, 1], the same for every frame (Eq. 5)

    Returns
    -------
    PolarGradients, (k, m), without rotations; faces with weight exactly 0
    (1) hold the base's (layer's) matrices bit for bit.

    Raises
    ------
    InvalidInput
        mismatched frame or face counts, weights of the wrong shape or outside [0, 1].
    """
    _check_same_shape(base.matrices.shape[:2], layer.matrices.shape[:2])
    weights = _check_weights(weights, base.n_faces)
    full = np.flatnonzero(weights == 1)
    mixed = np.flatnonzero((weights > 0) & (weights < 1))
    matrices = _output_matrices(base)
    matrices[:, full] = layer.matrices[:, full]
    if len(mixed):
        matrices[:, mixed] = _interpolated(*base.polar_at(mixed), *layer.polar_at(mixed),
                                           weights[mixed])
    return PolarGradients(matrices)


def compound_gradients(
    base: PolarGradients, layer: PolarGradients, weights: np.ndarray
) -> PolarGradients:
    """Multiply a layer's gradients, weighted against the identity, onto a base.

    D = D_base L_w with L_w = slerp(I, R_layer, w) ((1 - w) I + w S_layer).
    The layer acts first, in the rest frame, and the base carries it along:
    the order of Eq. 6's M R, so that a local motion (a wing beat) rides on
    the base's global one (a body turning), and a rest-shape change (a morph)
    is animated by the base (Fig. 10).

    Parameters
    ----------
    base : PolarGradients, (k, m), the identity for the rest pose
    layer : PolarGradients, (k, m)
    weights : (m,) float array in [0, 1]

    Returns
    -------
    PolarGradients, (k, m), without rotations; the base's matrices where the
    weight is 0, D_base D_layer where it is 1.

    Raises
    ------
    InvalidInput
        mismatched frame or face counts, weights of the wrong shape or outside [0, 1].
    """
    _check_same_shape(base.matrices.shape[:2], layer.matrices.shape[:2])
    weights = _check_weights(weights, layer.n_faces)
    full = np.flatnonzero(weights == 1)
    mixed = np.flatnonzero((weights > 0) & (weights < 1))
    matrices = _output_matrices(base)
    matrices[:, full] = base.matrices[:, full] @ layer.matrices[:, full]
    if len(mixed):
        rest = PolarGradients.identity(base.n_frames, len(mixed))
        weighted = _interpolated(rest.rotations, rest.matrices, *layer.polar_at(mixed),
                                 weights[mixed])
        matrices[:, mixed] = base.matrices[:, mixed] @ weighted
    return PolarGradients(matrices)


WRAPS = ("clamp", "loop")


def layer_length(n_layer: int, start: int, speed: float, wrap: str) -> int:
    """Output frames a layer needs to play once from ``start`` at ``speed``.

    Parameters
    ----------
    n_layer : int, frames of the layer's animation
    start : int, the output frame where the layer's first frame plays
    speed : float, layer frames per output frame
    wrap : "clamp" (hold the last frame) or "loop"

    Returns
    -------
    int
    """
    # A clamped layer ends on its last frame; a looped one ends where it wraps round.
    duration = (n_layer - 1) / speed + 1 if wrap == "clamp" else n_layer / speed
    return start + int(np.ceil(duration - 1e-9))


def layer_times(
    n_output: int, n_layer: int, start: int, speed: float, wrap: str
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Which layer frames each output frame shows.

    Output frame t shows layer time u = (t - start) speed, between frames
    ``lower`` and ``upper`` at ``fraction``; before ``start`` the layer is
    inactive.

    Returns
    -------
    active : (n_output,) bool array
    lower, upper : (n_output,) int64 arrays, layer frames
    fraction : (n_output,) float64 array in [0, 1), 0 where a frame is shown as it is
    """
    if wrap not in WRAPS:
        raise InvalidInput(f"wrap {wrap!r} is not one of {list(WRAPS)}")
    time = (np.arange(n_output) - start) * float(speed)
    active = time >= 0
    time = np.maximum(time, 0.0)
    if wrap == "clamp":
        time = np.minimum(time, n_layer - 1)
    lower = np.floor(time).astype(np.int64)
    fraction = time - lower
    upper = lower + 1
    if wrap == "loop":
        lower, upper = lower % n_layer, upper % n_layer
    else:
        upper = np.minimum(upper, n_layer - 1)
    return active, lower, upper, fraction


def retimed(gradients: PolarGradients, lower: np.ndarray, upper: np.ndarray,
            fraction: np.ndarray) -> PolarGradients:
    """Gradients at fractional frame times, interpolated between neighbouring frames.

    Parameters
    ----------
    gradients : PolarGradients, (k, m)
    lower, upper : (j,) int arrays, frames to interpolate between
    fraction : (j,) float array in [0, 1), 0 for a frame shown as it is

    Returns
    -------
    PolarGradients, (j, m)
    """
    between = np.flatnonzero(fraction > 0)
    if len(between) == 0 and np.array_equal(lower, np.arange(gradients.n_frames)):
        return gradients  # shown frame for frame
    matrices = gradients.matrices[lower]
    everywhere = np.ones(gradients.n_faces)
    for j in between:
        matrices[j] = blend_gradients(gradients.take_frames(lower[j:j + 1]),
                                      gradients.take_frames(upper[j:j + 1]),
                                      fraction[j] * everywhere).matrices[0]
    return PolarGradients(matrices)


def held_frames(gradients: PolarGradients, n_frames: int) -> PolarGradients:
    """The first ``n_frames`` frames, holding the last one when there are fewer."""
    if gradients.n_frames == n_frames:
        return gradients
    return gradients.take_frames(np.minimum(np.arange(n_frames), gradients.n_frames - 1))


def apply_layer(base: PolarGradients | None, layer: PolarGradients, weights: np.ndarray,
                mode: str, start: int = 0, speed: float = 1.0, wrap: str = "clamp",
                n_frames: int = 0) -> PolarGradients:
    """One layer of a synthesized animation laid over a base (paper 3.2.2 and section 4).

    Parameters
    ----------
    base : PolarGradients, (k_b, m), or None for the rest pose
    layer : PolarGradients, (k_l, m), a source animation mapped to the target
    weights : (m,) float array in [0, 1], where the layer applies
    mode : "blend" (interpolate base and layer) or "compound" (multiply the
        layer, interpolated with the identity, onto the base)
    start, speed, wrap : timing, see :func:`layer_times`
    n_frames : output frames; 0 for as many as the base and the layer need

    Returns
    -------
    PolarGradients, (n_frames, m); the base (its last frame held) where the
    layer is inactive.
    """
    if layer.n_faces != len(weights):
        raise InvalidInput(f"the layer has {layer.n_faces} faces but the weights "
                           f"{len(weights)}; are both of the same target?")
    if base is not None and base.n_faces != layer.n_faces:
        raise InvalidInput(f"the base has {base.n_faces} faces, the layer {layer.n_faces}")
    n_frames = n_frames or max(base.n_frames if base is not None else 1,
                               layer_length(layer.n_frames, start, speed, wrap))
    active, lower, upper, fraction = layer_times(n_frames, layer.n_frames, start, speed, wrap)
    if base is None:
        base = PolarGradients.identity(n_frames, layer.n_faces)
    base = held_frames(base, n_frames)
    timed = retimed(layer, lower[active], upper[active], fraction[active])
    combine = blend_gradients if mode == "blend" else compound_gradients
    if active.all():
        return combine(base, timed, weights)
    shown = np.flatnonzero(active)
    matrices = _output_matrices(base)
    matrices[shown] = combine(base.take_frames(shown), timed, weights).matrices
    return PolarGradients(matrices)


class LayerNode(Node):
    """Shared declaration of the two ways to lay a layer over a base."""

    mode = ""
    inputs = {"base": In(types.Gradients, optional=True,
                         doc="gradients laid so far (the rest pose when absent)"),
              "layer": In(types.Gradients, doc="a source mapped to the target (map_gradients)"),
              "weights": In(types.Weights, optional=True,
                            doc="where the layer applies (everywhere when absent)")}
    outputs = {"gradients": Out(types.Gradients)}
    params = {
        "start": Param("int", 0, range=(0, 100000), doc="output frame where the layer begins"),
        "speed": Param("float", 1.0, range=(1e-3, 1000.0), doc="layer frames per output frame"),
        "wrap": Param("str", "clamp", choices=WRAPS,
                      doc="after its last frame: hold it (clamp) or start over (loop)"),
        "frames": Param("int", 0, range=(0, 100000), doc="output frames; 0 for as many as needed"),
    }

    def compute(self, ctx, base, layer, weights, start, speed, wrap, frames):
        check_memory(layer.n_frames * layer.n_faces * 9 * 8, f"the {self.mode} of "
                     f"{layer.n_frames} frames x {layer.n_faces} faces")
        if weights is None:
            weights = np.ones(layer.n_faces)
        return apply_layer(base, layer, weights, self.mode, start, speed, wrap, frames)


@register
class Blend(LayerNode):
    """Blend a layer over a base by weight (3.2.2): SLERP rotations, lerp stretches."""

    type_id = "blend"
    mode = "blend"


@register
class Compound(LayerNode):
    """Compound a layer onto a base (3.2.2, Fig. 5, 10): D_base times the layer's weighted D."""

    type_id = "compound"
    mode = "compound"
