"""The paper's pipeline as graphs of nodes, end to end on generated meshes.

Each node type of the catalog runs here inside a graph at least once; the
kernels' own tests check them in isolation.
"""

from __future__ import annotations

import numpy as np
import pytest
from pipelines import plain_transfer
from synthetic import bending_tube, face_like, smoothstep

import animsynth.nodes.steps  # noqa: F401  (registers the node types)
from animsynth.graph import Graph, registry
from animsynth.nodes.formats import write_animation
from animsynth.nodes.kernels.linalg import SPDSolver
from animsynth.nodes.kernels.mesh import Animation, Mesh, bounding_box_diagonal
from animsynth.nodes.kernels.rotations import polar_decomposition
from animsynth.nodes.recipes import add_layer, add_transfer
from animsynth.runtime import Session


def transfer_graph(tmp_path, animation: Animation, pairs) -> Graph:
    """Source animation onto its own reference through every step of the paper (the recipe)."""
    write_animation(tmp_path / "source.npz", animation)
    g = Graph(tmp_path)
    source = g.add("source", "load_animation", path="source.npz")
    markers = g.add("markers", "load_markers", source=source["mesh"], target=source["mesh"],
                    pairs=pairs)
    layer = add_layer(g, "layer", "blend", source, source["mesh"], source["mesh"], markers,
                      scribble={"all": True})
    add_transfer(g, "result", source["mesh"], layer.gradients)
    return g


def aligned(frames: np.ndarray, reference: np.ndarray, anchor: int) -> np.ndarray:
    """Frames translated so that ``anchor`` is where it is in ``reference``."""
    return frames - frames[:, anchor:anchor + 1] + reference[anchor]


@pytest.fixture(scope="module")
def tube():
    return bending_tube(n_frames=4)


def test_self_transfer_through_every_step_reproduces_the_animation(tmp_path, tube):
    animation = tube.animation
    pairs = [[i, i] for i in range(0, animation.reference.n_vertices, 37)]
    result = Session(transfer_graph(tmp_path, animation, pairs), cache_dir=False).run()
    assert result.ok, result.failures
    np.testing.assert_array_equal(result["layer_weights"], 1.0)
    out = result["result"]
    anchor = int(result["result_system"].anchors[0])
    error = np.abs(aligned(animation.frames, animation.reference.vertices, anchor)
                   - out.frames).max()
    assert error <= 1e-6 * bounding_box_diagonal(animation.reference.vertices)
    np.testing.assert_array_equal(out.reference.faces, animation.reference.faces)


@pytest.mark.slow
def test_self_transfer_of_the_horse_gallop_reproduces_every_frame(tmp_path, data_dir):
    from animsynth.nodes.formats import read_animation

    gallop = read_animation(data_dir / "gallop" / "horse-gallop.npz")
    pairs = [[i, i] for i in range(0, gallop.reference.n_vertices, 97)]
    result = Session(transfer_graph(tmp_path, gallop, pairs), cache_dir=False).run()
    assert result.ok, result.failures
    anchor = int(result["result_system"].anchors[0])
    error = np.abs(aligned(gallop.frames, gallop.reference.vertices, anchor)
                   - result["result"].frames).max()
    assert error <= 1e-6 * bounding_box_diagonal(gallop.reference.vertices)


def test_scribble_change_reuses_both_factorizations(tmp_path, tube):
    pairs = [[i, i] for i in range(0, tube.animation.reference.n_vertices, 37)]
    session = Session(transfer_graph(tmp_path, tube.animation, pairs), cache_dir=False)
    first = session.run()
    blend_system, solver = first["layer_blend_system"], first["result_system"]
    factored, transfers_factored = SPDSolver.factored, solver.factorizations
    left = np.flatnonzero(tube.left).tolist()
    session.set("layer_scribble", "all", False)
    session.set("layer_scribble", "faces", left)
    result = session.run()
    assert result.statuses["layer_blend_system"] == "cached"
    assert result.statuses["result_system"] == "cached"
    assert {n for n, s in result.statuses.items() if s == "computed"} == {
        "layer_scribble", "layer_selection", "layer_weights", "layer", "result"}
    assert result["layer_blend_system"] is blend_system and result["result_system"] is solver
    # Counted where matrices are factored: a re-factoring blend or transfer fails here.
    assert SPDSolver.factored == factored and solver.factorizations == transfers_factored
    weights = result["layer_weights"]
    stiff = result["layer_partition"].parts >= 0
    assert (weights[stiff & tube.left] == 1).all() and (weights[stiff & tube.right] == 0).all()
    assert (stiff & tube.right).sum() > 0.8 * tube.right.sum()
    # The left half is rigid in the source, the right half now takes nothing: the
    # whole result barely moves from the rest pose.
    rest = tube.animation.reference.vertices
    assert np.abs(result["result"].frames - rest).max() < 0.1 * bounding_box_diagonal(rest)


def test_scribbling_the_moving_half_moves_it(tmp_path, tube):
    pairs = [[i, i] for i in range(0, tube.animation.reference.n_vertices, 37)]
    graph = transfer_graph(tmp_path, tube.animation, pairs)
    graph.nodes["layer_scribble"].params = {"faces": np.flatnonzero(tube.right).tolist()}
    result = Session(graph, cache_dir=False).run()
    weights = result["layer_weights"]
    stiff = result["layer_partition"].parts >= 0
    assert (weights[stiff & tube.right] == 1).all() and (weights[stiff & tube.left] == 0).all()
    flexible = weights[result["layer_partition"].parts < 0]
    assert ((flexible > 0) & (flexible < 1)).mean() > 0.5  # blended, not cut
    frames = result["result"].frames
    faces = tube.animation.reference.faces
    tip = np.unique(faces[tube.right])
    moved = np.linalg.norm(frames[-1, tip] - tube.animation.reference.vertices[tip], axis=1)
    assert moved.mean() > 0.5  # the right half swings by up to 90 degrees
    assert np.isfinite(frames).all()


def left_half_nod(tube, n_frames: int = 6) -> Animation:
    """The tube's left half rotating about the y axis (the other half and axis than the bend)."""
    vertices = tube.animation.reference.vertices
    x, y, z = vertices.T
    ramp = smoothstep((-x + 0.3) / 0.6)
    angles = np.radians(60) * (np.arange(1, n_frames + 1) / n_frames)[:, None] * ramp[None]
    cos, sin = np.cos(angles), np.sin(angles)
    frames = np.stack([x * cos + z * sin, np.broadcast_to(y, cos.shape), -x * sin + z * cos], -1)
    return Animation(tube.animation.reference, frames)


def layered_graph(tmp_path, tube, **timing) -> Graph:
    """The tube's bend on its right half, then a nod of its left half over it, timed."""
    write_animation(tmp_path / "right.npz", tube.animation)
    write_animation(tmp_path / "left.npz", left_half_nod(tube, tube.animation.n_frames))
    g = Graph(tmp_path)
    right = g.add("right", "load_animation", path="right.npz")
    left = g.add("left", "load_animation", path="left.npz")
    mesh = right["mesh"]
    right_grads = g.add("right_grads", "gradients", animation=right)
    left_grads = g.add("left_grads", "gradients", animation=left)
    right_faces = g.add("right_scribble", "scribble", mesh=mesh,
                        faces=np.flatnonzero(tube.right | tube.band).tolist())
    left_faces = g.add("left_scribble", "scribble", mesh=mesh,
                       faces=np.flatnonzero(tube.left | tube.band).tolist())
    right_w = g.add("right_w", "geodesic_weights", mesh=mesh, scribble=right_faces, distance=0.0)
    left_w = g.add("left_w", "geodesic_weights", mesh=mesh, scribble=left_faces, distance=0.0)
    first = g.add("first", "blend", layer=right_grads, weights=right_w, **timing.get("first", {}))
    second = g.add("second", "blend", base=first, layer=left_grads, weights=left_w,
                   **timing.get("second", {}))
    solver = g.add("solver", "transfer_system", mesh=mesh)
    g.add("result", "transfer", system=solver, gradients=second)
    return g


def test_layers_follow_their_own_source_at_their_own_time(tmp_path, tube):
    timing = {"first": {"start": 0, "speed": 1.0},
              "second": {"start": 3, "speed": 0.5, "fade": 0}}
    result = Session(layered_graph(tmp_path, tube, **timing), cache_dir=False).run()
    assert result.ok, result.failures
    k = tube.animation.n_frames  # 4: the second layer needs 3 + (4 - 1) / 0.5 + 1 = 10
    gradients = result["second"]
    assert gradients.n_frames == 10 and result["result"].n_frames == 10
    right = result["right_grads"].matrices
    left = result["left_grads"].matrices
    only_right = tube.right
    only_left = tube.left
    for t in range(10):
        # The right half plays its source from frame 0 and holds the last frame.
        np.testing.assert_allclose(gradients.matrices[t, only_right],
                                   right[min(t, k - 1), only_right], atol=1e-12)
        # The left half rests until frame 3, then plays at half speed: halfway
        # between two of its frames, it has turned by the mean of their angles.
        u = (t - 3) * 0.5
        shown = gradients.matrices[t, only_left]
        if u < 0:
            np.testing.assert_allclose(shown, np.broadcast_to(np.eye(3), shown.shape), atol=1e-12)
        elif u == int(u):
            np.testing.assert_allclose(shown, left[int(u), only_left], atol=1e-12)
        else:
            before, after = (rotation_angles(left[i, only_left]) for i in (int(u), int(u) + 1))
            np.testing.assert_allclose(rotation_angles(shown), (before + after) / 2, atol=1e-9)


def rotation_angles(matrices: np.ndarray) -> np.ndarray:
    """Angle of the polar rotation of each (3, 3) matrix."""
    return 2 * np.arccos(np.clip(polar_decomposition(matrices)[0][..., 0], -1.0, 1.0))


def test_looping_layer_wraps_round(tmp_path, tube):
    timing = {"first": {"wrap": "loop", "frames": 9}, "second": {"start": 0}}
    result = Session(layered_graph(tmp_path, tube, **timing), cache_dir=False).run()
    gradients = result["first"].matrices
    assert gradients.shape[0] == 9
    np.testing.assert_array_equal(gradients[4], gradients[0])
    np.testing.assert_array_equal(gradients[8], gradients[0])


def test_compound_onto_rest_equals_blend_and_two_compounds_add_angles(tmp_path, tube):
    write_animation(tmp_path / "bend.npz", tube.animation)
    g = Graph(tmp_path)
    bend = g.add("bend", "load_animation", path="bend.npz")
    grads = g.add("grads", "gradients", animation=bend)
    mesh = bend["mesh"]
    scribble = g.add("scribble", "scribble", mesh=mesh, faces=np.flatnonzero(tube.right).tolist())
    weights = g.add("weights", "geodesic_weights", mesh=mesh, scribble=scribble, distance=0.2)
    g.add("blended", "blend", layer=grads, weights=weights)
    once = g.add("once", "compound", layer=grads, weights=weights)
    g.add("twice", "compound", base=once, layer=grads)
    result = Session(g, cache_dir=False).run()
    np.testing.assert_allclose(result["once"].matrices, result["blended"].matrices, atol=1e-12)
    # Everywhere weight 1 on top of the first compound: on the right half the bend
    # (about z) is applied twice, so the angle doubles.
    rotation = polar_decomposition(result["twice"].matrices[:, tube.right])[0]
    single = polar_decomposition(result["grads"].matrices[:, tube.right])[0]
    np.testing.assert_allclose(2 * np.arccos(rotation[..., 0]), 4 * np.arccos(single[..., 0]),
                               atol=1e-9)


def test_pose_moves_the_part_and_its_band_only_and_reuses_the_factorization(tmp_path, tube):
    write_animation(tmp_path / "bend.npz", tube.animation)
    g = Graph(tmp_path)
    bend = g.add("bend", "load_animation", path="bend.npz")
    mesh = bend["mesh"]
    grads = g.add("grads", "gradients", animation=bend)
    scribble = g.add("scribble", "scribble", mesh=mesh, faces=np.flatnonzero(tube.right).tolist())
    weights = g.add("weights", "geodesic_weights", mesh=mesh, scribble=scribble, distance=0.1)
    rest = g.add("rest", "blend", layer=grads, weights=weights, frames=1, start=1)
    pose = g.add("pose", "pose", weights=weights, axis=[0, 0, 1], angle=30.0)
    # Anchored at the far end, so that what stays still is measured against a fixed point.
    far_end = int(np.argmin(tube.animation.reference.vertices[:, 0]))
    solver = g.add("solver", "transfer_system", mesh=mesh, anchors=[far_end])
    g.add("posed", "transfer", system=solver, gradients=rest, rotations=pose)
    session = Session(g, cache_dir=False)
    result = session.run()
    reference = tube.animation.reference.vertices
    frame = result["posed"].frames[0]
    faces = tube.animation.reference.faces
    right = np.unique(faces[tube.right])
    moved = np.linalg.norm(frame - reference, axis=1)
    # How far the half travels depends on where the band puts the pivot (geodesic
    # distances); the angle it turned, checked below, is the exact measure.
    assert moved[right].mean() > 0.4
    # Least squares lets the edit leak a little past the band's edge, not further.
    touched = np.unique(faces[result["weights"] > 0])
    band_edge = reference[touched, 0].min()
    far = reference[:, 0] < band_edge - 0.5
    assert far.sum() > 100 and moved[far].max() < 0.1 * moved[right].mean()
    # The right half turned by 30 degrees as a whole: its edge directions rotate.
    edge = frame[right[-1]] - frame[right[0]]
    rest_edge = reference[right[-1]] - reference[right[0]]
    cos = edge @ rest_edge / np.linalg.norm(edge) / np.linalg.norm(rest_edge)
    assert np.degrees(np.arccos(np.clip(cos, -1, 1))) == pytest.approx(30.0, abs=1.0)
    session.set("pose", "angle", -20.0)
    again = session.run()
    assert again.statuses["solver"] == "cached"
    assert {n for n, s in again.statuses.items() if s == "computed"} == {"pose", "posed"}


def test_geodesic_mode_blends_two_expressions_on_a_face(tmp_path):
    face = face_like(subdivisions=3, n_frames=3)
    write_animation(tmp_path / "mouth.npz", face.mouth)
    write_animation(tmp_path / "brow.npz", face.brow)
    g = Graph(tmp_path)
    mouth = g.add("mouth", "load_animation", path="mouth.npz")
    brow = g.add("brow", "load_animation", path="brow.npz")
    mesh = mouth["mesh"]
    mouth_grads = g.add("mouth_grads", "gradients", animation=mouth)
    brow_grads = g.add("brow_grads", "gradients", animation=brow)
    lower = g.add("lower", "scribble", mesh=mesh,
                  spheres=[[*face.mouth_center.tolist(), 0.35]])
    weights = g.add("weights", "geodesic_weights", mesh=mesh, scribble=lower, distance=0.15)
    blended = g.add("blended", "blend", base=brow_grads, layer=mouth_grads, weights=weights)
    solver = g.add("solver", "transfer_system", mesh=mesh)
    g.add("talk", "transfer", system=solver, gradients=blended)
    result = Session(g, cache_dir=False).run()
    assert result.ok, result.failures
    talk = result["talk"].frames
    near_mouth = np.linalg.norm(face.mesh.vertices - face.mouth_center, axis=1) < 0.2
    near_brow = np.linalg.norm(face.mesh.vertices - face.brow_center, axis=1) < 0.2
    # Each region follows its own expression (up to the anchor's gauge).
    mouth_motion = face.mouth.frames[-1] - face.mesh.vertices
    brow_motion = face.brow.frames[-1] - face.mesh.vertices
    got = talk[-1] - face.mesh.vertices
    assert np.abs(got[near_mouth] - mouth_motion[near_mouth]).mean() < 0.3 * np.abs(
        mouth_motion[near_mouth]).mean()
    assert np.abs(got[near_brow] - brow_motion[near_brow]).mean() < 0.3 * np.abs(
        brow_motion[near_brow]).mean()


def test_every_algorithm_node_type_runs_in_these_tests():
    import inspect

    source = inspect.getsource(inspect.getmodule(test_every_algorithm_node_type_runs_in_these_tests))
    steps = {f"animsynth.nodes.{name}" for name in (
        "gradients", "indicator", "warp", "correspondence", "partition", "scribble", "blend",
        "interpolate", "transfer", "pose")}
    algorithm = {t for t in registry.type_ids() if registry.get(t).__module__ in steps}
    missing = {t for t in algorithm if f'"{t}"' not in source}
    assert not missing, f"node types without a graph test here: {sorted(missing)}"


def test_results_do_not_depend_on_units(tmp_path, tube):
    source = tube.animation
    target = Mesh(source.reference.vertices * [1.3, 0.8, 1.1], source.reference.faces)
    pairs = [[i, i] for i in range(0, target.n_vertices, 29)]
    (tmp_path / "m").mkdir()
    (tmp_path / "mm").mkdir()
    metres = plain_transfer(tmp_path / "m", source, target, pairs).run()
    millimetres = plain_transfer(
        tmp_path / "mm", Animation(Mesh(source.reference.vertices * 1000, source.reference.faces),
                                   source.frames * 1000),
        Mesh(target.vertices * 1000, target.faces), pairs).run()
    assert metres.ok and millimetres.ok
    a, b = metres["corr"], millimetres["corr"]
    # The same averaging, face for face; the weights are Gaussians of distances over
    # face sizes, computed in each unit, so they agree to the precision of the warp
    # (least squares solved in each unit), not bit for bit.
    assert a.nnz > target.n_faces
    np.testing.assert_array_equal(a.indices, b.indices)
    np.testing.assert_array_equal(a.indptr, b.indptr)
    assert abs(a - b).max() < 1e-5
    np.testing.assert_allclose(millimetres["result"].frames, 1000 * metres["result"].frames,
                               rtol=1e-6, atol=1e-6 * 1000 * bounding_box_diagonal(target.vertices))


@pytest.mark.parametrize("layered", [True, False], ids=["two timed layers", "pose edit"])
def test_transfers_from_the_moved_faces_alone_equal_whole_transfers(tmp_path, tube, monkeypatch,
                                                                    layered):
    """The transfer node sums its right-hand sides over the faces its gradients record as
    moved (for any share of them and any number of frames here); the frames are those of
    the whole sum."""
    from animsynth.nodes.kernels import layering, transfer

    monkeypatch.setattr(transfer, "_MOVED_FRAMES", 1)

    if layered:
        timing = {"second": {"start": 2, "speed": 0.5, "fade": 2}}
        graph, result_node = layered_graph(tmp_path, tube, **timing), "result"
    else:
        write_animation(tmp_path / "bend.npz", tube.animation)
        graph = Graph(tmp_path)
        bend = graph.add("bend", "load_animation", path="bend.npz")
        mesh = bend["mesh"]
        scribble = graph.add("scribble", "scribble", mesh=mesh,
                             faces=np.flatnonzero(tube.right).tolist()[:40])
        weights = graph.add("weights", "geodesic_weights", mesh=mesh, scribble=scribble,
                            distance=0.1)
        rest = graph.add("rest", "blend", layer=graph.add("grads", "gradients", animation=bend),
                         weights=weights, frames=3)
        pose = graph.add("pose", "pose", weights=weights, axis=[0, 0, 1], angle=30.0)
        solver = graph.add("solver", "transfer_system", mesh=mesh)
        graph.add("posed", "transfer", system=solver, gradients=rest, rotations=pose)
        result_node = "posed"
    sums = []
    original = transfer._Factored._gradient_sides
    monkeypatch.setattr(transfer._Factored, "_gradient_sides",
                        lambda self, g, moved, *only: sums.append(moved) or original(self, g, moved,
                                                                                    *only))
    compact = layering._blend_from_rest
    frames = {}
    for share in (1.0, -1.0):  # from the moved faces always, and never
        monkeypatch.setattr(transfer, "_MOVED_SHARE", share)
        if share < 0:  # and blends over the rest pose storing every face
            monkeypatch.setattr(layering, "_blend_from_rest",
                                lambda layer, weights: compact(layer, weights).full())
        frames[share] = Session(graph.copy(), cache_dir=False).run()[result_node].frames
    assert sums and all(moved is not None for moved in sums)
    diagonal = bounding_box_diagonal(tube.animation.reference.vertices)
    np.testing.assert_allclose(frames[1.0], frames[-1.0], rtol=0, atol=1e-12 * diagonal)
    assert np.abs(frames[1.0] - tube.animation.reference.vertices).max() > 0.01 * diagonal
