"""The example graphs for the paper's figures run as they are and do what they say."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import animsynth.nodes  # noqa: F401
from animsynth.graph import load_graph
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


def test_fig09_applies_the_sources_at_their_own_times():
    result = run("fig09-timing.json", targets=["animation", "arms_weights", "tail_weights"])
    animation = result["animation"]
    assert animation.n_frames == 96  # the tail starts at frame 48 and plays 48 frames
    faces = animation.reference.faces
    motion = np.linalg.norm(animation.frames - animation.reference.vertices, axis=2)
    arms = np.unique(faces[result["arms_weights"] == 1])
    tail = np.unique(faces[result["tail_weights"] == 1])
    assert motion[:24, arms].max() > 0.3  # waving from the start
    assert motion[:48, tail].max() < 0.05 * motion[48:, tail].max()  # still until frame 48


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
