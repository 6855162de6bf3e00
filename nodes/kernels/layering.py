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

Layers and time (section 4, Fig. 9: sources applied at different times).
:func:`apply_layer` lays one layer over a base: output frame t shows the
layer at time (t - start) speed, held at its last frame (clamp) or wrapped
round (loop) after it. The output has as many frames as the base has or the
longest layer needs (:func:`layer_length`), and a looping layer fills that
length whatever the order of the layers: a layer node only sees the layers
below it, so a stack that would move on after its last frame keeps its
recipe (:class:`LayeredGradients`) and a later, longer layer computes the
frames it lacks (:func:`played`). A layer that starts after frame 0 eases in
over ``fade`` frames (:func:`fade_in`) instead of popping in. A layer shorter
than the output, and a base that is held, are reported through ``warn``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from enum import Enum

import numpy as np

from animsynth.nodes.kernels.errors import InvalidInput
from animsynth.nodes.kernels.gradients import MovedGradients, PolarGradients
from animsynth.nodes.kernels.parallel import threaded_blocks
from animsynth.nodes.kernels.rotations import matrices_from_quaternions, rotation_entries, slerp


def _interpolated(start_rotations: np.ndarray, start_stretches: np.ndarray,
                  end_rotations: np.ndarray, end_stretches: np.ndarray,
                  t: np.ndarray) -> np.ndarray:
    """R S from SLERP of rotations (k, p, 4) and lerp of stretches (k, p, 3, 3) by t (p,)."""
    rotations = slerp(start_rotations, end_rotations, np.broadcast_to(t, start_rotations.shape[:-1]))
    stretches = (1.0 - t)[:, None, None] * start_stretches + t[:, None, None] * end_stretches
    return matrices_from_quaternions(rotations) @ stretches


def interpolated_from_rest(rotations: np.ndarray, matrices: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Gradients a fraction ``t`` of the way from the rest pose to D = R S (3.2.2).

    The same as SLERP from the identity to R and a lerp from the identity to
    S, D_t = R_t ((1 - t) I + t S), computed without forming S: since
    R_t S = R_t R^T D = R_(t-1) D, D_t = (1 - t) R_t + t R_(t-1) D, where R_u
    turns by u times R's angle about R's axis. One matrix product a face
    instead of three, which matters at production sizes (19,000 fractional
    faces x 48 frames at Elephant size).

    Parameters
    ----------
    rotations : (k, p, 4) float array, R as unit quaternions w-x-y-z with w >= 0
    matrices : (k, p, 3, 3) float array, D
    t : (p,) float array in [0, 1]

    Returns
    -------
    (k, p, 3, 3) float64 array

    Examples
    --------
    >>> turn = np.array([[[np.cos(0.5), 0, 0, np.sin(0.5)]]])     # 1 radian about z
    >>> d = 2.0 * matrices_from_quaternions(turn)                  # turned and scaled by 2
    >>> half = interpolated_from_rest(turn, d, np.array([0.5]))[0, 0]
    >>> bool(np.allclose(half, 1.5 * matrices_from_quaternions(
    ...     np.array([np.cos(0.25), 0, 0, np.sin(0.25)]))))
    True
    """
    out = np.empty(matrices.shape)

    def interpolate(block: slice) -> None:
        out[:, block] = _from_rest(rotations[:, block], matrices[:, block], t[block])

    threaded_blocks(interpolate, matrices.shape[1], _block_faces(len(rotations)))
    return out


def _block_faces(n_frames: int) -> int:
    """Faces per block of an interpolation: about 12,000 matrices, so that the dozen
    temporaries of a block stay in the processor's cache (2x faster than one pass
    over everything)."""
    return max(1, _BLOCK_MATRICES // max(n_frames, 1))


def _from_rest(rotations: np.ndarray, matrices: np.ndarray, t: np.ndarray) -> np.ndarray:
    """:func:`interpolated_from_rest` of one block of faces.

    With R_t = R_(t-1) R, D_t = R_(t-1) ((1 - t) R + t D): one power of the
    rotation (two sines and a cosine fewer than R_t and R_(t-1)), computed
    on the matrices' entries as arrays of their own (structure of arrays),
    which halves the time against products of (..., 3, 3) stacks.
    """
    w, x, y, z = np.moveaxis(rotations, -1, 0)
    vector = np.sqrt(x * x + y * y + z * z)  # |q| sin(h), h half R's angle
    length2 = w * w + vector * vector
    half = np.arctan2(vector, w)
    t = np.asarray(t, dtype=np.float64)
    back = (t - 1.0) * half
    # q^(t-1) = (cos((t-1) h), sin((t-1) h) v / (|q| sin(h))), with
    # sin(u h) / sin(h) -> u as h -> 0.
    tiny = half < _TINY_HALF_ANGLE
    ratio = np.where(tiny, (t - 1.0) / np.sqrt(length2),
                     np.sin(back) / np.where(tiny, 1.0, vector))
    power = rotation_entries(np.cos(back), ratio * x, ratio * y, ratio * z, 2.0)
    rotation = rotation_entries(w, x, y, z, 2.0 / length2)
    mixed = [[(1.0 - t) * rotation[i][j] + t * matrices[..., i, j] for j in range(3)]
             for i in range(3)]
    out = np.empty(matrices.shape)
    for i in range(3):
        for j in range(3):
            out[..., i, j] = (power[i][0] * mixed[0][j] + power[i][1] * mixed[1][j]
                              + power[i][2] * mixed[2][j])
    return out


# Below this half angle (radians) a rotation's axis is numerical noise; its powers are
# taken as linear in the quaternion's vector part.
_TINY_HALF_ANGLE = 1e-9
_BLOCK_MATRICES = 12_288
# Frames per block when a base's matrices are copied.
_COPIED_FRAMES = 4


def _output_matrices(base: PolarGradients, layer: PolarGradients | None = None,
                     taken: np.ndarray | None = None) -> np.ndarray:
    """A writable C-ordered copy of the base's matrices, to be overwritten where a layer
    applies; with ``layer``, its matrices at the faces ``taken`` ((j,) int) instead.

    The order is asked for because the base may be the rest pose's broadcast
    identity, whose plain copy keeps a layout that is not C-contiguous; such
    an array is copied again by everything that reads it flat (hashing, the
    transfer), 0.3 s a scribble change at Elephant size. Frames are copied on
    every core: at Elephant size (290 MB) 0.048 s against 0.072 s on one. The
    layer's faces are copied in the same blocks of frames, while they are in
    cache, instead of through a gathered copy of all frames (12,000 faces of
    weight 1, 41 MB, at Elephant size).
    """
    out = np.empty(base.matrices.shape)

    def copy(frames: slice) -> None:
        out[frames] = base.matrices[frames]
        if layer is not None:
            out[frames, taken] = layer.matrices[frames, taken]

    threaded_blocks(copy, base.n_frames, _COPIED_FRAMES)
    return out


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
    _check_same_shape((base.n_frames, base.n_faces), (layer.n_frames, layer.n_faces))
    weights = _check_weights(weights, base.n_faces)
    if base.is_rest_pose():
        return _blend_from_rest(layer, weights)
    full = np.flatnonzero(weights == 1)
    mixed = np.flatnonzero((weights > 0) & (weights < 1))
    matrices = _output_matrices(base, layer, full)
    if len(mixed):
        matrices[:, mixed] = _interpolated(*base.polar_at(mixed), *layer.polar_at(mixed),
                                           weights[mixed])
    return PolarGradients(matrices, moved=_moved_faces(base, weights))


def _blend_from_rest(layer: PolarGradients, weights: np.ndarray) -> MovedGradients:
    """:func:`blend_gradients` over the rest pose: only the faces of nonzero weight are
    stored, the layer's where the weight is 1, interpolated from the identity elsewhere."""
    moved = np.flatnonzero(weights > 0)
    taken = weights[moved] == 1
    full, full_at = moved[taken], np.flatnonzero(taken)
    mixed, mixed_at = moved[~taken], np.flatnonzero(~taken)
    matrices = np.empty((layer.n_frames, len(moved), 3, 3))

    def copy(frames: slice) -> None:
        matrices[frames, full_at] = layer.matrices[frames, full]

    def interpolate(block: slice) -> None:
        # Gathered, interpolated and stored a block at a time, in cache.
        faces = mixed[block]
        matrices[:, mixed_at[block]] = _from_rest(*_layer_polar(layer, faces), weights[faces])

    threaded_blocks(copy, layer.n_frames, _COPIED_FRAMES)
    threaded_blocks(interpolate, len(mixed), _block_faces(layer.n_frames))
    return MovedGradients(matrices, moved, layer.n_faces)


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
        weighted = interpolated_from_rest(*_layer_polar(layer, mixed), weights[mixed])
        matrices[:, mixed] = base.matrices[:, mixed] @ weighted
    return PolarGradients(matrices, moved=_moved_faces(base, weights))


def _moved_faces(base: PolarGradients, weights: np.ndarray) -> np.ndarray | None:
    """The faces of a layer laid over ``base`` that may not be at rest: the base's
    moved faces and every face of nonzero weight; None where the base's are unknown."""
    if base.moved is None:
        return None
    moved = weights > 0
    moved[base.moved] = True
    return np.flatnonzero(moved)


def _layer_polar(layer: PolarGradients, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The rotations (k, j, 4) and matrices (k, j, 3, 3) of a layer's faces, rotations
    decomposed where the layer does not carry them."""
    rotations = layer.rotations[:, faces] if layer.rotations is not None \
        else layer.polar_at(faces)[0]
    return rotations, layer.matrices[:, faces]


class LayerMode(str, Enum):
    """How a layer combines with its base (3.2.2)."""

    BLEND = "blend"  # interpolate base and layer by the weight
    COMPOUND = "compound"  # multiply the weighted layer onto the base

    def __str__(self) -> str:
        return self.value


class Wrap(str, Enum):
    """What a layer shows after its last frame."""

    CLAMP = "clamp"  # hold the last frame
    LOOP = "loop"  # start over

    def __str__(self) -> str:
        return self.value


MODES = tuple(m.value for m in LayerMode)
WRAPS = tuple(w.value for w in Wrap)


def layer_mode(mode: str) -> LayerMode:
    """The mode named ``mode``; an unknown name is an error, never a silent default."""
    try:
        return LayerMode(mode)
    except ValueError:
        raise InvalidInput(f"layer mode {mode!r} is not one of {list(MODES)}") from None


def wrap_of(wrap: str) -> Wrap:
    """The wrap named ``wrap``; an unknown name is an error."""
    try:
        return Wrap(wrap)
    except ValueError:
        raise InvalidInput(f"wrap {wrap!r} is not one of {list(WRAPS)}") from None

# Output frames over which a layer that starts after frame 0 eases in. On
# fig09-timing.json a layer's first pose lies up to 9 typical frame steps from
# the pose under it; the steepest step of a smoothstep ramp over F frames is
# 1.5 / (F + 1) of that jump, under twice a typical step for F >= 6. Twelve
# frames (half a second at 24 fps) leave room for larger jumps.
FADE = 12

Warn = Callable[[str], None]


def layer_length(n_layer: int, start: int, speed: float, wrap: str, fade: int = 0) -> int:
    """Output frames a layer needs: to ease in and play once from ``start`` at ``speed``.

    This is the layer's share of the output length rule: a stack of layers has
    as many frames as its base or its longest layer needs (see
    :func:`apply_layer`); a looping layer needs one cycle and fills whatever
    length the others give.

    Parameters
    ----------
    n_layer : int, frames of the layer's animation
    start : int, the output frame where the layer's first frame plays
    speed : float, layer frames per output frame
    wrap : "clamp" (hold the last frame) or "loop"
    fade : int, output frames of the ease-in (:func:`fade_in`)

    Returns
    -------
    int
    """
    # A clamped layer ends on its last frame; a looped one ends where it wraps round.
    duration = (n_layer - 1) / speed + 1 if wrap == "clamp" else n_layer / speed
    eased = fade + 1 if start > 0 else 0
    return start + max(int(np.ceil(duration - 1e-9)), eased)


def fade_in(n_output: int, start: int, fade: int) -> np.ndarray:
    """How much of a layer each output frame shows while it eases in.

    A layer's first pose is in general far from the pose under it, so that
    switching it on in one frame makes the mesh jump (10% of the diagonal on
    Fig. 9's legs). Its blending weights (Eq. 5) are scaled by a smoothstep
    ramp instead, from 0 at frame ``start - 1`` to 1 at ``start + fade``. A
    layer that starts at frame 0 begins with the output, with nothing shown
    before it to jump from, and does not ease in. Nor does a layer ease out:
    a clamped layer holds its last pose and a looping one repeats until the
    output ends, so none switches off within the output (the end of a clamped
    layer stops its motion without moving the mesh).

    Parameters
    ----------
    n_output : int, output frames
    start : int, the layer's first output frame
    fade : int, output frames of the ramp, >= 0

    Returns
    -------
    (n_output,) float64 array in [0, 1]; 0 before ``start``.
    """
    time = np.arange(n_output) - start
    if start == 0 or fade == 0:
        return (time >= 0).astype(np.float64)
    x = np.clip((time + 1) / (fade + 1), 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def layer_times(
    n_output: int, n_layer: int, start: int, speed: float, wrap: str
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Which layer frames each output frame shows.

    Output frame t shows layer time u = (t - start) speed, between frames
    ``lower`` and ``upper`` at ``fraction``; before ``start`` the layer is
    inactive. A clamped layer shows its last frame after it; a looping one
    wraps u round its frame count, for as many output frames as asked.

    Returns
    -------
    active : (n_output,) bool array
    lower, upper : (n_output,) int64 arrays, layer frames
    fraction : (n_output,) float64 array in [0, 1), 0 where a frame is shown as it is
    """
    wrap = wrap_of(wrap)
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
    if len(between) == 0:
        # Whole frames keep their polar rotations: blending them needs no decomposition.
        return gradients.take_frames(lower)
    matrices = gradients.matrices[lower]
    everywhere = np.ones(gradients.n_faces)
    for j in between:
        matrices[j] = blend_gradients(gradients.take_frames(lower[j:j + 1]),
                                      gradients.take_frames(upper[j:j + 1]),
                                      fraction[j] * everywhere).matrices[0]
    # Frames interpolated between two of the same faces' frames rest where both do.
    return PolarGradients(matrices, moved=gradients.moved)


def held_frames(gradients: PolarGradients, n_frames: int) -> PolarGradients:
    """The first ``n_frames`` frames, holding the last one when there are fewer."""
    if gradients.n_frames == n_frames:
        return gradients
    return gradients.take_frames(np.minimum(np.arange(n_frames), gradients.n_frames - 1))


@dataclass(frozen=True, eq=False)
class LayerRecipe:
    """One layer as :func:`apply_layer` laid it: enough to play it past its computed frames.

    Attributes
    ----------
    base : PolarGradients (k_b, m) or None for the rest pose
    layer : PolarGradients (k_l, m)
    weights : (m,) float64 array in [0, 1]
    mode : the :class:`LayerMode`
    start, speed, wrap, fade : the layer's timing
    """

    base: PolarGradients | None
    layer: PolarGradients
    weights: np.ndarray
    mode: LayerMode
    start: int
    speed: float
    wrap: Wrap
    fade: int


@dataclass(frozen=True, eq=False)
class LayeredGradients(PolarGradients):
    """Gradients of a stack of layers that moves on after its last frame.

    A looping layer fills whatever length the layers laid after it give, but
    a layer node only sees the layers before it. When something in a stack
    would still move after the frames computed (a loop, a clamped layer cut
    short), the stack's result keeps its recipe, and a later layer that needs
    more frames computes them (:func:`played`) instead of holding the last.

    The recipe refers to the layer's and the base's gradients, which are in
    memory anyway (they are upstream outputs); a disk cache entry of such a
    stack stores them again. Stacks of clamped layers need no recipe: their
    last frame is what they show after it.

    Attributes
    ----------
    recipe : LayerRecipe, the top layer; its base may be LayeredGradients in turn
    """

    recipe: LayerRecipe | None = None


def _note(warn: Warn | None, message: str) -> None:
    if warn is not None:
        warn(message)


def _timing_note(n_layer: int, start: int, speed: float, wrap: str, n_output: int,
                 who: str) -> str | None:
    """What a layer shorter than the output does for the rest of it, or None."""
    timing = f"({wrap}, start {start}, speed {speed:g}, {n_layer} frames)"
    if start >= n_output:
        return (f"{who} {timing} starts after the output's last frame {n_output - 1}: "
                "it is not shown")
    if wrap == "clamp":
        last = start + int(np.ceil((n_layer - 1) / speed - 1e-9))
        if last < n_output - 1:
            return (f"{who} {timing} plays out by output frame {last} and holds its last "
                    f"frame for the remaining {n_output - 1 - last} of the {n_output} frames")
        return None
    # A looping layer that starts over to fill the output does what it was asked to:
    # saying so on every run of a graph with a walk cycle would bury the warnings that
    # matter (a clamped layer that freezes), so it is not a warning.
    return None


def played(gradients: PolarGradients, first: int, end: int, warn: Warn | None = None,
           who: str = "the base") -> PolarGradients:
    """Frames ``first`` to ``end - 1`` of an animation's gradients, played on past its end.

    A stack whose recipe is kept (:class:`LayeredGradients`) computes the
    frames after its last one, so its looping layers keep looping; any other
    gradients hold their last frame.

    Parameters
    ----------
    gradients : PolarGradients, (k, m)
    first, end : int, 0 <= first < end
    warn : callable(str), optional, told what a layer shorter than ``end`` does
    who : str, how a warning names ``gradients``

    Returns
    -------
    PolarGradients, (end - first, m)
    """
    k = gradients.n_frames
    if first == 0 and end == k:
        return gradients
    recipe = getattr(gradients, "recipe", None)
    if end <= k or recipe is None:
        if end > k:
            _note(warn, f"{who} has {k} frames, fewer than the output's {end}: its last "
                        f"frame is held for frames {k}-{end - 1}")
        return _frames(gradients, np.minimum(np.arange(first, end), k - 1))
    computed = _laid_frames(recipe, max(first, k), end, warn, "a layer below this one")
    if first >= k:
        return computed
    stored = gradients.take_frames(np.arange(first, k))
    moved = (None if stored.moved is None or computed.moved is None
             else np.union1d(stored.moved, computed.moved))
    return PolarGradients(np.concatenate([stored.matrices, computed.matrices]), moved=moved)


def _frames(gradients: PolarGradients, indices: np.ndarray) -> PolarGradients:
    """``take_frames``, keeping the rest pose's broadcast identity a broadcast."""
    if not gradients.is_uniform():
        return gradients.take_frames(indices)
    return PolarGradients(
        np.broadcast_to(gradients.matrices[:1], (len(indices),) + gradients.matrices.shape[1:]),
        None if gradients.rotations is None else
        np.broadcast_to(gradients.rotations[:1], (len(indices),) + gradients.rotations.shape[1:]),
        gradients.moved)


def _laid_frames(recipe: LayerRecipe, first: int, end: int, warn: Warn | None,
                 who: str) -> PolarGradients:
    """Output frames ``first`` to ``end - 1`` of a layer laid over its base (3.2.2).

    Frames where the layer has fully eased in take the layer with its
    weights; frames still easing in take it with the weights scaled by
    :func:`fade_in`; frames before its start keep the base.
    """
    layer, weights = recipe.layer, recipe.weights
    note = _timing_note(layer.n_frames, recipe.start, recipe.speed, recipe.wrap, end, who)
    if note is not None and end > first:
        _note(warn, note)
    base = (PolarGradients.identity(end - first, layer.n_faces) if recipe.base is None
            else played(recipe.base, first, end, warn,
                        "the base" if who == "this layer" else "the base of a layer below"))
    _, lower, upper, fraction = layer_times(end, layer.n_frames, recipe.start, recipe.speed,
                                            recipe.wrap)
    lower, upper, fraction = lower[first:], upper[first:], fraction[first:]
    shown = fade_in(end, recipe.start, recipe.fade)[first:]
    combine = blend_gradients if recipe.mode is LayerMode.BLEND else compound_gradients
    full = np.flatnonzero(shown == 1)
    if len(full) == end - first:  # the common case: no copy of the base's frames
        return combine(base, retimed(layer, lower, upper, fraction), weights)
    matrices = _output_matrices(base)
    if len(full):
        matrices[full] = combine(_frames(base, full),
                                 retimed(layer, lower[full], upper[full], fraction[full]),
                                 weights).matrices
    # Each frame easing in has its own weights; there are ``fade`` of them per layer.
    for j in np.flatnonzero((shown > 0) & (shown < 1)):
        one = slice(j, j + 1)
        matrices[j] = combine(_frames(base, np.array([j])),
                              retimed(layer, lower[one], upper[one], fraction[one]),
                              shown[j] * weights).matrices[0]
    return PolarGradients(matrices, moved=_moved_faces(base, weights))


def _plays_on(recipe: LayerRecipe, n_frames: int) -> bool:
    """Whether a stack's frames after ``n_frames`` differ from its last computed one."""
    if recipe.wrap == "loop":
        return True
    base = recipe.base
    if base is not None and (getattr(base, "recipe", None) is not None
                             or base.n_frames > n_frames):
        return True
    settled = recipe.start + max(int(np.ceil((recipe.layer.n_frames - 1) / recipe.speed - 1e-9)),
                                 recipe.fade if recipe.start > 0 else 0)
    return settled > n_frames - 1


def apply_layer(base: PolarGradients | None, layer: PolarGradients, weights: np.ndarray,
                mode: str, start: int = 0, speed: float = 1.0, wrap: str = "clamp",
                n_frames: int = 0, fade: int = FADE,
                warn: Warn | None = None) -> PolarGradients:
    """One layer of a synthesized animation laid over a base (paper 3.2.2, section 4, Fig. 9).

    Output frame t shows the layer at time (t - start) speed (:func:`layer_times`),
    blended or compounded onto the base's frame t with the blending weights,
    scaled while the layer eases in (:func:`fade_in`).

    Output length: ``n_frames`` when given; otherwise as many frames as the
    base has or the layer needs (:func:`layer_length`: a clamped layer until
    it has eased in and played its last frame, a looping one for one cycle),
    whichever is more. Past its own needs a clamped layer holds its last
    frame and a looping one starts over, for as long as the output lasts;
    a base shorter than the output is played on (:func:`played`): its
    looping layers keep looping, the rest holds. A stack of layers therefore
    has as many frames as its longest layer needs, and its looping layers
    fill that length whatever their order.

    Parameters
    ----------
    base : PolarGradients, (k_b, m), or None for the rest pose
    layer : PolarGradients, (k_l, m), a source animation mapped to the target
    weights : (m,) float array in [0, 1], where the layer applies (Eq. 5)
    mode : "blend" (interpolate base and layer) or "compound" (multiply the
        layer, interpolated with the identity, onto the base)
    start, speed, wrap : timing, see :func:`layer_times`
    n_frames : output frames; 0 for as many as the base and the layer need
    fade : output frames over which the layer eases in, see :func:`fade_in`
    warn : callable(str), optional; told when a layer or the base is shorter
        than the output, and what it does for the rest

    Returns
    -------
    PolarGradients, (n_frames, m), a :class:`LayeredGradients` when frames
    after the last would move on (a loop); the base where the layer is
    inactive.

    Raises
    ------
    InvalidInput
        an unknown mode or wrap, a negative fade, weights or a base that do
        not fit the layer.
    """
    mode, wrap = layer_mode(mode), wrap_of(wrap)
    if fade < 0:
        raise InvalidInput(f"fade {fade} must be 0 or more frames")
    if layer.n_faces != len(weights):
        raise InvalidInput(f"the layer has {layer.n_faces} faces but the weights "
                           f"{len(weights)}; are both of the same target?")
    if base is not None and base.n_faces != layer.n_faces:
        raise InvalidInput(f"the base has {base.n_faces} faces, the layer {layer.n_faces}")
    n_frames = n_frames or max(base.n_frames if base is not None else 1,
                               layer_length(layer.n_frames, start, speed, wrap, fade))
    recipe = LayerRecipe(base, layer, _check_weights(weights, layer.n_faces), mode, int(start),
                         float(speed), wrap, int(fade))
    laid = _laid_frames(recipe, 0, n_frames, warn, "this layer")
    if not _plays_on(recipe, n_frames):
        return laid
    return LayeredGradients(laid.matrices, laid.rotations, laid.moved, recipe=recipe)


def laid_frames(base: PolarGradients | None, layers: Sequence[LayerRecipe], first: int,
                end: int) -> PolarGradients:
    """Output frames ``first`` to ``end - 1`` of layers laid one over another, alone.

    What a stack of :func:`apply_layer` calls gives for those frames, without
    computing the others: each layer's base is the stack below it, played for
    just those frames (:func:`played` through a recipe with no stored frame).
    A preview of the frame on screen costs one frame's blend a layer instead
    of the whole animation's.

    Parameters
    ----------
    base : PolarGradients, (k_b, m), under the lowest layer; None for the rest pose
    layers : LayerRecipe, lowest first; their own ``base`` is ignored
    first, end : int, 0 <= first < end

    Returns
    -------
    PolarGradients, (end - first, m)
    """
    if not layers or not 0 <= first < end:
        raise InvalidInput(f"frames {first} to {end - 1} of {len(layers)} layers: need at "
                           "least one layer and 0 <= first < end")
    below, recipe = base, None
    for layer in layers:
        recipe = replace(layer, base=below)
        n_faces = layer.layer.n_faces
        below = LayeredGradients(np.empty((0, n_faces, 3, 3)), recipe=recipe)
    return _laid_frames(recipe, first, end, None, "this layer")


MAX_OUTPUT_FRAMES = 100_000
"""The most frames a layer may make (over an hour at 24 fps); more is a mistake in its timing."""
