"""The example graphs for the paper's figures run as they are and do what they say."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import animsynth.nodes.steps  # noqa: F401  (registers the node types)
from animsynth.graph import load_graph
from animsynth.nodes.kernels.layering import FADE
from animsynth.nodes.kernels.mesh import bounding_box_diagonal
from animsynth.runtime import Session

GRAPHS = Path(__file__).resolve().parents[1] / "graphs"
DATA = GRAPHS.parents[1] / "shared" / "data"


def run(name: str, targets=None):
    result = Session(load_graph(GRAPHS / name), cache_dir=False).run(targets=targets)
    assert result.ok, [str(f) for f in result.failures]
    return result


@pytest.mark.parametrize("path", sorted(GRAPHS.glob("*.json")), ids=lambda p: p.name)
def test_every_example_graph_validates(path):
    if "shared/data" in path.read_text() and not DATA.is_dir():
        pytest.skip(f"{path.name} reads ../shared/data, which is absent")
    assert load_graph(path).nodes


def test_fig05_compounds_the_tail_swing_onto_the_stomp():
    result = run("fig05-compound.json", targets=["stomp_and_swing", "tail_weights"])
    tail = result["tail_weights"] == 1
    assert tail.sum() > 50
    base = result["monster_gradients"].matrices[:, tail]
    layer = result["tail_mapped"].matrices[:, tail]
    np.testing.assert_allclose(result["stomp_and_swing"].matrices[:, tail], base @ layer,
                               atol=1e-12)


def test_fig05_compounding_leaves_the_body_with_the_stomp():
    result = run("fig05-compound.json", targets=["animation", "stomp", "tail_weights"])
    animation, stomp = result["animation"], result["stomp"]
    diagonal = bounding_box_diagonal(animation.reference.vertices)
    body = np.unique(animation.reference.faces[result["tail_weights"] == 0])
    moved = np.linalg.norm(animation.frames[:, body] - stomp.frames[:, body], axis=2)
    assert moved.max() <= 1e-3 * diagonal
    tail = np.unique(animation.reference.faces[result["tail_weights"] == 1])
    swing = np.linalg.norm(animation.frames[:, tail] - stomp.frames[:, tail], axis=2)
    assert swing.max() > 0.05 * diagonal  # and the tail swings
    # The stomp alone carries the source's root motion: it is the source, bobbing included.
    assert np.abs(stomp.frames - result["monster"].frames).max() <= 1e-6 * diagonal


@pytest.fixture(scope="module")
def fig09():
    return run("fig09-timing.json", targets=["animation", "arms_weights", "legs_weights",
                                             "tail_weights"])


def frame_steps(animation, vertices=None) -> np.ndarray:
    """(k - 1,) largest vertex move between consecutive frames, over the bbox diagonal."""
    frames = animation.frames if vertices is None else animation.frames[:, vertices]
    steps = np.linalg.norm(np.diff(frames, axis=0), axis=2).max(axis=1)
    return steps / bounding_box_diagonal(animation.reference.vertices)


def test_fig09_applies_the_sources_at_their_own_times(fig09):
    animation = fig09["animation"]
    assert animation.n_frames == 96  # the tail starts at frame 48 and plays 48 frames
    faces = animation.reference.faces
    motion = np.linalg.norm(animation.frames - animation.reference.vertices, axis=2)
    arms = np.unique(faces[fig09["arms_weights"] == 1])
    tail = np.unique(faces[fig09["tail_weights"] == 1])
    assert motion[:24, arms].max() > 0.3  # waving from the start
    assert motion[:48, tail].max() < 0.05 * motion[48:, tail].max()  # still until frame 48


def test_fig09_looping_legs_gallop_in_every_frame_to_the_end(fig09):
    # The legs layer (start 24, speed 2, loop) needs 48 frames; the tail makes the
    # output 96 long, and the legs must keep galloping to its end, not stand still.
    legs = np.unique(fig09["animation"].reference.faces[fig09["legs_weights"] == 1])
    steps = frame_steps(fig09["animation"], legs)
    assert steps[24:].min() > 0.002
    assert not any("legs" in w or "loop" in w for w in fig09.states["tail"].warnings)


def test_fig09_layers_ease_in_without_popping(fig09):
    steps = frame_steps(fig09["animation"])
    typical = np.median(steps)
    for start in (24, 48):  # the legs and the tail begin
        around = steps[start - 1:start + FADE + 1]  # from the step onto the first frame
        assert around.max() <= 2 * typical, (start, around.max() / typical)


def test_fig10_morphs_while_running():
    result = run("fig10-morph.json", targets=["morph_while_running"])
    expected = result["running"].matrices @ result["morphing"].matrices
    np.testing.assert_allclose(result["morph_while_running"].matrices, expected, atol=1e-12)
    animation = run("fig10-morph.json", targets=["animation"])["animation"]
    extent = np.ptp(animation.frames, axis=1)
    assert extent[-1, 1] > 1.05 * extent[0, 1]  # the neck has grown by the last frame


def test_fig11_blends_two_expressions_by_geodesic_distance():
    result = run("fig11-expressions.json", targets=["expressions", "mouth_weights"])
    weights = result["mouth_weights"]
    assert (weights == 1).sum() > 20 and (weights == 0).sum() > 1000
    assert ((weights > 0) & (weights < 1)).sum() > 20  # a band, not a cut
    gradients = result["expressions"].matrices
    mouth, elsewhere = weights == 1, weights == 0
    np.testing.assert_array_equal(gradients[:, mouth], result["smile_mapped"].matrices[:, mouth])
    np.testing.assert_array_equal(gradients[:, elsewhere],
                                  result["brow_mapped"].matrices[:, elsewhere])
