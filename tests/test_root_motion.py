"""Root motion: anchors that follow the source instead of staying put (paper section 5)."""

from pathlib import Path

import numpy as np
import pytest
from synthetic import bending_tube, icosphere

import animsynth.nodes.steps  # noqa: F401  (registers the node types)
from animsynth.graph import Graph
from animsynth.nodes.formats import write_animation
from animsynth.nodes.kernels.errors import InvalidInput
from animsynth.nodes.kernels.gradients import deformation_gradients
from animsynth.nodes.kernels.mesh import Animation, Mesh, bounding_box_diagonal
from animsynth.nodes.kernels.transfer import DeformationTransfer, root_targets
from animsynth.runtime import Session

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"


def travelling_tube(n_frames: int = 6) -> Animation:
    """The bending tube, also moving forward and bobbing up and down: a gallop in miniature."""
    tube = bending_tube(n_frames=n_frames, n_along=16, n_around=10).animation
    t = np.arange(n_frames)
    travel = np.stack([0.8 * t, 0.3 * np.sin(t), 0.1 * t ** 2], axis=1)
    return Animation(tube.reference, tube.frames + travel[:, None, :])


def self_transfer(animation: Animation, anchors=None, scale: float = 1.0) -> np.ndarray:
    """``animation`` transferred onto its own reference (times ``scale``) with root motion."""
    vertices, faces = animation.reference.vertices, animation.reference.faces
    solver = DeformationTransfer(scale * vertices, faces, anchors)
    gradients = deformation_gradients(vertices, faces, animation.frames)
    targets = root_targets(solver.reference, faces, solver.anchors, vertices, faces,
                           animation.frames)
    return solver.solve_following(gradients, targets)


def relative_error(result: np.ndarray, frames: np.ndarray) -> float:
    return float(np.abs(result - frames).max() / bounding_box_diagonal(frames[0]))


def test_root_motion_reproduces_a_travelling_animation_onto_itself():
    animation = travelling_tube()
    assert relative_error(self_transfer(animation), animation.frames) <= 1e-6
    # Without it the anchor stays at rest and the travel is lost.
    mesh = animation.reference
    still = DeformationTransfer(mesh.vertices, mesh.faces).solve(
        deformation_gradients(mesh.vertices, mesh.faces, animation.frames))
    assert relative_error(still, animation.frames) > 0.1


def test_root_motion_follows_every_anchor_of_several():
    animation = travelling_tube()
    tip = int(np.argmax(animation.reference.vertices[:, 0]))
    anchors = np.array([0, tip, len(animation.reference.vertices) // 2])
    assert relative_error(self_transfer(animation, anchors), animation.frames) <= 1e-6


def test_root_motion_is_scaled_by_the_size_ratio():
    animation = travelling_tube()
    result = self_transfer(animation, scale=3.0)
    assert relative_error(result, 3.0 * animation.frames) <= 1e-6


def test_each_component_follows_its_own_source_part():
    sphere = icosphere(1)
    vertices = np.concatenate([sphere.vertices, sphere.vertices + [3.0, 0.0, 0.0]])
    faces = np.concatenate([sphere.faces, sphere.faces + sphere.n_vertices])
    rng = np.random.default_rng(4)
    frames = vertices + 0.03 * rng.normal(size=(3,) + vertices.shape)
    frames[:, :sphere.n_vertices] += np.array([[0.0, 0, 0], [1.0, 0, 0], [2.0, 1, 0]])[:, None]
    frames[:, sphere.n_vertices:] -= np.array([[0.0, 0, 0], [0.0, 2, 0], [0.0, 4, 1]])[:, None]
    result = self_transfer(Animation(Mesh(vertices, faces), frames))
    assert relative_error(result, frames) <= 1e-6


def test_root_targets_need_a_correspondence_between_different_meshes():
    tube = travelling_tube()
    sphere = icosphere(1)
    with pytest.raises(InvalidInput, match="give the correspondence"):
        root_targets(sphere.vertices, sphere.faces, np.array([0]), tube.reference.vertices,
                     tube.reference.faces, tube.frames)


def root_motion_graph(folder: Path, animation: Animation, **params) -> Graph:
    """Gradients of an animation transferred onto its own reference by the transfer node."""
    write_animation(folder / "source.npz", animation)
    g = Graph(folder)
    source = g.add("source", "load_animation", path="source.npz")
    gradients = g.add("gradients", "gradients", animation=source)
    system = g.add("system", "transfer_system", mesh=source["mesh"])
    g.add("result", "transfer", system=system, gradients=gradients, source=source, **params)
    return g


def test_transfer_node_carries_root_motion(tmp_path):
    animation = travelling_tube()
    result = Session(root_motion_graph(tmp_path, animation, root_motion=True),
                     cache_dir=False).run()
    assert result.ok, [str(f) for f in result.failures]
    assert relative_error(result["result"].frames, animation.frames) <= 1e-6


def test_transfer_node_carries_root_motion_for_chosen_frames(tmp_path):
    animation = travelling_tube()
    graph = root_motion_graph(tmp_path, animation, root_motion=True, frames=[4, 1])
    frames = Session(graph, cache_dir=False).run()["result"].frames
    assert relative_error(frames, animation.frames[[4, 1]]) <= 1e-6


def test_transfer_node_carries_root_motion_through_a_correspondence(tmp_path):
    from pipelines import plain_transfer

    animation = travelling_tube()
    mesh = animation.reference
    pairs = [[i, i] for i in range(0, mesh.n_vertices, 17)]
    session = plain_transfer(tmp_path, animation, mesh, pairs)
    session.graph.nodes["result"].params["root_motion"] = True
    session.graph.nodes["result"].inputs.update(source="source", correspondence="corr")
    result = session.run()
    assert result.ok, [str(f) for f in result.failures]
    assert relative_error(result["result"].frames, animation.frames) <= 1e-6


def test_root_motion_without_a_source_is_an_error(tmp_path):
    graph = root_motion_graph(tmp_path, travelling_tube(), root_motion=True)
    del graph.nodes["result"].inputs["source"]
    result = Session(graph, cache_dir=False).run()
    assert not result.ok
    assert "connect it to the transfer's 'source' input" in str(result.failures[0])


def test_a_source_without_root_motion_is_reported(tmp_path):
    result = Session(root_motion_graph(tmp_path, travelling_tube()), cache_dir=False).run()
    assert result.ok
    assert any("root_motion is off" in w for w in result.states["result"].warnings)


@pytest.mark.slow
def test_root_motion_reproduces_horse_gallop_onto_itself(tmp_path):
    path = DATA / "gallop" / "horse-gallop.npz"
    if not path.exists():
        pytest.skip(f"real data not found at {path} (../shared/data beside the repo)")
    data = np.load(path)
    gallop = Animation(Mesh(data["reference"].astype(np.float64), data["faces"].astype(np.int64)),
                       data["frames"].astype(np.float64))
    result = Session(root_motion_graph(tmp_path, gallop, root_motion=True), cache_dir=False).run()
    assert result.ok, [str(f) for f in result.failures]
    assert relative_error(result["result"].frames, gallop.frames) <= 1e-6
