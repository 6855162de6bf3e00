"""Layers over time (Fig. 9): output length, looping to the end, easing in, warnings."""

import numpy as np
import pytest

from animsynth.graph.hashing import content_hash
from animsynth.nodes.kernels.errors import InvalidInput
from animsynth.nodes.kernels.gradients import PolarGradients
from animsynth.nodes.kernels.layering import FADE, LayeredGradients, apply_layer, fade_in, layer_length
from animsynth.runtime import codec

M = 5  # faces


def rotating(k: int, step: float, seed: int = 0) -> PolarGradients:
    """k frames of every face turned about its own axis by step * (frame + 1): all distinct."""
    from animsynth.nodes.kernels.rotations import axis_angle_quaternions, matrices_from_quaternions

    axes = np.random.default_rng(seed).normal(size=(M, 3))
    angles = step * (np.arange(k)[:, None] + 1) * np.ones(M)
    return PolarGradients.from_matrices(matrices_from_quaternions(
        axis_angle_quaternions(np.broadcast_to(axes, (k, M, 3)), angles)))


def collect():
    said = []
    return said, said.append


def test_output_has_as_many_frames_as_the_longest_layer_needs():
    loop = apply_layer(None, rotating(4, 0.1), np.ones(M), "blend", wrap="loop")
    assert loop.n_frames == 4  # one cycle
    longer = apply_layer(loop, rotating(10, 0.05, seed=1), np.zeros(M), "blend", start=0)
    assert longer.n_frames == 10
    assert layer_length(10, start=3, speed=0.5, wrap="clamp") == 3 + 18 + 1
    assert layer_length(4, start=3, speed=1.0, wrap="clamp", fade=FADE) == 3 + FADE + 1


def test_a_looping_layer_keeps_looping_under_a_longer_layer():
    layer = rotating(4, 0.1)
    loop = apply_layer(None, layer, np.ones(M), "blend", wrap="loop", speed=2.0)
    assert loop.n_frames == 2 and isinstance(loop, LayeredGradients)
    # A later layer on other faces (weight 0 here) makes the output 9 frames long.
    top = apply_layer(loop, rotating(9, 0.2, seed=1), np.zeros(M), "compound")
    assert top.n_frames == 9
    for t in range(9):
        np.testing.assert_allclose(top.matrices[t], layer.matrices[(2 * t) % 4], atol=1e-12)
    # The same as asking the looping layer for 9 frames itself.
    direct = apply_layer(None, layer, np.ones(M), "blend", wrap="loop", speed=2.0, n_frames=9)
    np.testing.assert_allclose(top.matrices, direct.matrices, atol=1e-12)


def test_a_loop_two_layers_down_keeps_looping():
    layer = rotating(3, 0.1)
    loop = apply_layer(None, layer, np.ones(M), "blend", wrap="loop")
    middle = apply_layer(loop, rotating(2, 0.3, seed=2), np.zeros(M), "blend")
    top = apply_layer(middle, rotating(8, 0.3, seed=3), np.zeros(M), "blend")
    assert top.n_frames == 8
    shown = [int(np.argmin([np.abs(top.matrices[t] - f).max() for f in layer.matrices]))
             for t in range(8)]
    assert shown == [0, 1, 2, 0, 1, 2, 0, 1]


def test_clamped_stacks_hold_their_last_frame_and_keep_no_recipe():
    layer = rotating(3, 0.1)
    clamped = apply_layer(None, layer, np.ones(M), "blend")
    assert getattr(clamped, "recipe", None) is None  # nothing moves after frame 2: nothing to keep
    top = apply_layer(clamped, rotating(6, 0.1, seed=1), np.zeros(M), "blend")
    np.testing.assert_allclose(top.matrices[5], layer.matrices[2], atol=1e-12)


def test_fade_in_ramps_smoothly_from_the_start_and_not_at_frame_zero():
    ramp = fade_in(20, start=4, fade=6)
    assert np.all(ramp[:4] == 0) and np.all(ramp[10:] == 1)
    assert np.all(np.diff(ramp[3:11]) > 0) and 0 < ramp[4] < 0.1
    assert np.all(fade_in(5, start=0, fade=6) == 1)


def test_a_layer_eases_in_over_fade_frames():
    layer = PolarGradients.from_matrices(np.broadcast_to(
        rotating(1, 1.0).matrices, (30, M, 3, 3)).copy())  # one pose, held: only the fade moves
    laid = apply_layer(None, layer, np.ones(M), "blend", start=5, fade=8)
    angle = np.arccos(np.clip((np.trace(laid.matrices[:, 0], axis1=-2, axis2=-1) - 1) / 2, -1, 1))
    assert np.all(angle[:5] < 1e-12)
    np.testing.assert_allclose(angle[13:], 1.0, atol=1e-9)
    steps = np.diff(angle)
    # Smoothstep over 8 frames: the steepest step is 1.5 / 9 of the whole turn, not all of it.
    assert steps.max() <= 1.5 / 9 + 1e-9
    without = apply_layer(None, layer, np.ones(M), "blend", start=5, fade=0)
    assert np.isclose(np.abs(without.matrices[5] - without.matrices[4]).max(),
                      np.abs(layer.matrices[0] - np.eye(3)).max())


def test_unknown_mode_is_an_error_not_a_compound():
    with pytest.raises(InvalidInput, match="layer mode 'blnd' is not one of"):
        apply_layer(None, rotating(3, 0.1), np.ones(M), mode="blnd")


@pytest.mark.parametrize("bad", [{"wrap": "bounce"}, {"fade": -1}])
def test_bad_timing_is_an_error(bad):
    with pytest.raises(InvalidInput):
        apply_layer(None, rotating(3, 0.1), np.ones(M), "blend", **bad)


def test_layers_shorter_than_the_output_say_what_they_do():
    said, warn = collect()
    clamped = apply_layer(None, rotating(3, 0.1), np.ones(M), "blend", n_frames=6, warn=warn)
    assert clamped.n_frames == 6
    assert said == ["this layer (clamp, start 0, speed 1, 3 frames) plays out by output frame 2 "
                    "and holds its last frame for the remaining 3 of the 6 frames"]
    said.clear()
    loop = apply_layer(None, rotating(4, 0.1), np.ones(M), "blend", wrap="loop", speed=2.0,
                       warn=warn)
    assert said == []  # one cycle: nothing to say
    apply_layer(loop, rotating(7, 0.1), np.zeros(M), "blend", warn=warn)
    assert said == []  # a loop that starts over to fill the output does what it was asked
    said.clear()
    apply_layer(rotating(2, 0.1), rotating(4, 0.1), np.ones(M), "blend", warn=warn)
    assert said == ["the base has 2 frames, fewer than the output's 4: its last frame is held "
                    "for frames 2-3"]


def test_layered_gradients_survive_the_disk_cache_and_hash():
    loop = apply_layer(None, rotating(4, 0.1), np.ones(M), "blend", wrap="loop")
    back = codec.loads(codec.dumps(loop))
    assert isinstance(back, LayeredGradients) and content_hash(back) == content_hash(loop)
    longer = [apply_layer(g, rotating(9, 0.1), np.zeros(M), "blend").matrices
              for g in (loop, back)]
    np.testing.assert_array_equal(*longer)
