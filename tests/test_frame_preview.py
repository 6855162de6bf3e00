"""The frame on screen first (issue 18): a layered graph's frame solved alone is that
frame of the whole run, for every way layers are timed and combined."""

from __future__ import annotations

import json

import numpy as np
import pytest

from animsynth.graph.fileformat import graph_from_json
from animsynth.nodes.kernels.gradients import PolarGradients
from animsynth.nodes.kernels.layering import LayerMode, LayerRecipe, Wrap, apply_layer, laid_frames
from animsynth.nodes.kernels.rotations import matrices_from_quaternions
from animsynth.nodes.recipes import frame_preview
from animsynth.runtime.cli import DEMO_GRAPH, load_plugins
from animsynth.runtime.session import Session


def random_gradients(rng: np.random.Generator, k: int, m: int) -> PolarGradients:
    quaternions = rng.normal(size=(k, m, 4))
    quaternions /= np.linalg.norm(quaternions, axis=-1, keepdims=True)
    quaternions[..., 0] = np.abs(quaternions[..., 0])
    stretch = np.eye(3) + 0.1 * rng.normal(size=(k, m, 3, 3))
    return PolarGradients(matrices_from_quaternions(quaternions) @ stretch)


def test_laid_frames_are_the_stacks_frames_bit_for_bit():
    rng = np.random.default_rng(3)
    m = 40
    base, wings, legs = (random_gradients(rng, k, m) for k in (10, 7, 5))
    weights = rng.uniform(size=(2, m))
    weights[0, :8], weights[0, 8:16] = 0.0, 1.0  # untouched and fully laid faces too
    looping = apply_layer(base, wings, weights[0], "blend", start=2, speed=0.7, wrap="loop",
                          fade=3)
    stack = apply_layer(looping, legs, weights[1], "compound", start=0, speed=1.3, wrap="clamp")
    recipes = [LayerRecipe(None, wings, weights[0], LayerMode.BLEND, 2, 0.7, Wrap.LOOP, 3),
               LayerRecipe(None, legs, weights[1], LayerMode.COMPOUND, 0, 1.3, Wrap.CLAMP, 6)]
    for frame in range(stack.n_frames):
        alone = laid_frames(base, recipes, frame, frame + 1)
        np.testing.assert_array_equal(alone.matrices[0], stack.matrices[frame])
    # A wrong timing must show: the preview is not just any frame of the stack.
    shifted = [recipes[0], LayerRecipe(None, legs, weights[1], LayerMode.COMPOUND, 1, 1.3,
                                       Wrap.CLAMP, 6)]
    assert not np.allclose(laid_frames(base, shifted, 4, 5).matrices[0], stack.matrices[4])


@pytest.fixture(scope="module")
def monster_session(tmp_path_factory):
    """graphs/monster.json at 2,000 triangles a creature, layers timed three ways."""
    load_plugins()
    document = json.loads(DEMO_GRAPH.read_text())
    nodes = document["nodes"]
    for spec in nodes.values():
        if spec["type"] == "creature":
            spec["params"]["triangles"] = 2000
    nodes["wings"]["params"] = {"start": 5, "wrap": "loop", "speed": 0.8}
    nodes["legs"]["type"] = "compound"
    nodes["arms"]["params"] = {"start": 3, "fade": 4, "speed": 1.5}
    document["nodes"] = {k: v for k, v in nodes.items()
                         if not v["type"].startswith(("save_", "render_"))}
    return Session(graph_from_json(document, tmp_path_factory.mktemp("preview")), cache_dir=False)


def test_the_frame_on_screen_is_that_frame_of_the_whole_run(monster_session):
    session = monster_session
    session.run(["animation"])
    session.set("wings_scribble", "spheres", [[-0.1, 1.55, 0.85, 0.5], [-0.1, 1.55, -0.85, 0.5]])
    preview = frame_preview(session.graph, "animation")
    assert [spec.id for spec in preview.layers] == ["wings", "legs", "arms"]
    assert preview.base == "monster_gradients"
    needs = session.run(preview.nodes())
    # Only what the preview reads ran: no layer node, no transfer.
    assert not {"wings", "legs", "arms", "animation"} & set(needs.statuses)
    frames = {frame: preview.solve(needs, frame) for frame in (0, 4, 23, 47)}
    whole = session.run(["animation"])["animation"].frames
    for frame, vertices in frames.items():
        np.testing.assert_allclose(vertices, whole[frame], rtol=0, atol=1e-10)
    # The preview follows the edit: frame 23 moved with the new scribble.
    assert np.abs(frames[23] - whole[22]).max() > 1e-6


def test_a_transfer_without_layers_or_of_chosen_frames_has_no_preview(monster_session):
    graph = monster_session.graph.copy()
    graph.nodes["animation"].inputs["gradients"] = "monster_gradients"
    assert frame_preview(graph, "animation") is None
    graph = monster_session.graph.copy()
    graph.nodes["animation"].params["frames"] = [0]
    assert frame_preview(graph, "animation") is None
