"""Procedural creatures: closed surfaces, skinning, motions, landmarks, and their nodes."""

from __future__ import annotations

from functools import cache

import numpy as np
import pytest

import animsynth.nodes.steps  # noqa: F401  (registers the node types)
from animsynth.graph import Graph
from animsynth.graph.hashing import content_hash
from animsynth.nodes.kernels.creatures import (
    KINDS,
    STARTS_AT_REST,
    creature_frames,
    creature_landmarks,
    creature_mesh,
    creature_skeleton,
    landmark_markers,
    motion_names,
    regional_frames,
)
from animsynth.nodes.kernels.errors import InvalidInput
from animsynth.nodes.kernels.implicit import (
    RoundCones,
    closed_surface_problems,
    euler_characteristic,
    round_cone_distances,
    signed_volume,
    smooth_minimum,
    vertices_off_grid_corners,
)
from animsynth.nodes.kernels.mesh import edge_face_incidence, face_areas, vertex_components
from animsynth.nodes.kernels.skeleton import (
    SkeletonBuilder,
    bone_transforms,
    joint_rotations,
    skinned_vertices,
    skinning_weights,
)
from animsynth.runtime import Session

DEMO_TRIANGLES = 4000


@cache
def creature(kind: str, seed: int = 0, triangles: int = DEMO_TRIANGLES, size: float = 1.0):
    skeleton = creature_skeleton(kind, seed=seed, size=size)
    mesh = creature_mesh(skeleton, triangles)
    return skeleton, mesh, creature_landmarks(kind, skeleton, mesh)


@cache
def motion(kind: str, name: str, frames: int = 24, size: float = 1.0) -> np.ndarray:
    skeleton, mesh, landmarks = creature(kind, size=size)
    return creature_frames(kind, name, skeleton, mesh, landmarks, frames)


def travel(frames: np.ndarray, vertex: int) -> float:
    """Largest distance a vertex gets from its position in frame 0."""
    return float(np.linalg.norm(frames[:, vertex] - frames[0, vertex], axis=1).max())


def one_cone(start, end, r0, r1, normal=(0.0, 0.0, 1.0), flatness=1.0) -> RoundCones:
    return RoundCones(np.array([start], float), np.array([end], float), np.array([r0]),
                      np.array([r1]), np.array([normal], float), np.array([flatness]),
                      np.array([0.0]))


# --- kernels on cases known by hand -------------------------------------------------


def test_round_cone_distance_of_a_capsule_and_a_cone_by_hand():
    capsule = one_cone((0, 0, 0), (2, 0, 0), 0.25, 0.25)
    points = np.array([[1, 1, 0], [3, 0, 0], [-1, 0, 0], [1, 0, 0], [2.3, 0.4, 0]], float)
    expected = [0.75, 0.75, 0.75, -0.25, 0.25]
    np.testing.assert_allclose(round_cone_distances(points, capsule)[:, 0], expected)
    # A cone from radius 1 to 0.5 over length 2: a point on the side at mid-length is on it.
    cone = one_cone((0, 0, 0), (2, 0, 0), 1.0, 0.5)
    sine = 0.25
    on_side = np.array([[sine * 1.0, np.sqrt(1 - sine**2) * 1.0, 0.0]])  # the tangent point
    np.testing.assert_allclose(round_cone_distances(on_side, cone), 0.0, atol=1e-12)
    np.testing.assert_allclose(round_cone_distances(on_side * 2, cone), 1.0, atol=1e-12)


def test_flattened_cone_is_thin_across_its_normal_only():
    blade = one_cone((0, 0, 0), (2, 0, 0), 0.5, 0.5, normal=(0, 1, 0), flatness=0.2)
    points = np.array([[1, 0.1, 0], [1, 0, 0.5], [1, 0.2, 0]], float)
    d = round_cone_distances(points, blade)[:, 0]
    np.testing.assert_allclose(d[:2], 0.0, atol=1e-12)
    assert d[2] > 0


def test_smooth_minimum_is_min_far_apart_and_a_quarter_width_below_when_equal():
    a = np.array([0.0, 0.0, 1.0])
    b = np.array([5.0, 0.0, 1.0])
    np.testing.assert_allclose(smooth_minimum(a, b, 0.4), [0.0, -0.1, 0.9])
    np.testing.assert_array_equal(smooth_minimum(a, b, 0.0), np.minimum(a, b))


def test_marching_cube_vertices_are_moved_off_grid_corners_along_their_edge():
    vertices = np.array([[2.0, 3.0, 4.01], [1.0, 5.99, 7.0], [0.5, 0.5, 0.5], [1.0, 2.0, 3.4]])
    moved = vertices_off_grid_corners(vertices, margin=0.1)
    np.testing.assert_allclose(moved, [[2, 3, 4.1], [1, 5.9, 7], [0.5, 0.5, 0.5], [1, 2, 3.4]])


def test_bone_transforms_rotate_children_about_the_joint_and_stretch_moves_them():
    b = SkeletonBuilder("root", (0.0, 0.0, 0.0))
    b.bone("upper", "root", (1.0, 0.0, 0.0), (0.1, 0.1))
    b.bone("lower", "upper", (2.0, 0.0, 0.0), (0.1, 0.1))
    skeleton = b.build()
    quarter = joint_rotations(1, 3, [(1, np.array([0.0, 0.0, 1.0]), np.array([np.pi / 2]))])
    transforms = bone_transforms(skeleton, quarter)
    tip = transforms[0, 2] @ np.array([2.0, 0.0, 0.0, 1.0])
    np.testing.assert_allclose(tip, [0.0, 2.0, 0.0], atol=1e-12)  # the whole chain turned up
    scales = np.ones((1, 3, 2))
    scales[0, 1] = (2.0, 3.0)  # upper bone twice as long, three times as thick
    transforms = bone_transforms(skeleton, joint_rotations(1, 3, []), scales=scales)
    np.testing.assert_allclose(transforms[0, 2] @ [2.0, 0.0, 0.0, 1.0], [3.0, 0.0, 0.0])
    np.testing.assert_allclose(transforms[0, 1] @ [0.5, 0.1, 0.0, 1.0], [1.0, 0.3, 0.0])
    np.testing.assert_allclose(transforms[0, 2, :, :3], np.eye(3))  # the child is not scaled


def test_skin_weights_sum_to_one_and_the_rest_pose_reproduces_the_mesh():
    skeleton, mesh, _ = creature("biped")
    skin = skinning_weights(mesh.vertices, skeleton)
    np.testing.assert_allclose(skin.weights.sum(axis=1), 1.0)
    assert np.all(skin.weights >= 0) and np.all(skin.bones >= 1)
    rest = bone_transforms(skeleton, joint_rotations(1, skeleton.n_joints, []))
    np.testing.assert_allclose(skinned_vertices(mesh.vertices, skin, rest)[0], mesh.vertices,
                               atol=1e-12)


def test_skin_weights_are_shared_at_a_knee_and_owned_mid_bone():
    skeleton, mesh, _ = creature("biped")
    skin = skinning_weights(mesh.vertices, skeleton)
    knee, hip = skeleton.index("knee_left"), skeleton.index("hip_left")
    shin, thigh = skeleton.index("ankle_left"), knee
    weight = np.zeros((mesh.n_vertices, skeleton.n_joints))
    np.put_along_axis(weight, skin.bones, skin.weights, axis=1)
    positions = skeleton.positions
    at_knee = np.argmin(np.linalg.norm(mesh.vertices - positions[knee], axis=1))
    mid_thigh = np.argmin(np.linalg.norm(
        mesh.vertices - (positions[knee] + positions[hip]) / 2 - [0.1, 0, 0], axis=1))
    assert weight[at_knee, thigh] > 0.2 and weight[at_knee, shin] > 0.2
    assert weight[mid_thigh, thigh] > 0.9


# --- surfaces -------------------------------------------------------------------------


@pytest.mark.parametrize("kind", sorted(KINDS))
def test_creature_surface_is_closed_manifold_outward_and_genus_zero(kind):
    _, mesh, _ = creature(kind)
    v, f = mesh.vertices, mesh.faces
    _, _, counts = edge_face_incidence(f)
    assert np.all(counts == 2)
    assert euler_characteristic(len(v), f) == 2
    assert vertex_components(len(v), f)[0] == 1
    assert signed_volume(v, f) > 0
    assert face_areas(v, f).min() > 1e-3 * face_areas(v, f).mean()
    assert len(np.unique(f)) == len(v)
    assert closed_surface_problems(v, f) == []


def test_closed_surface_problems_names_each_defect():
    _, mesh, _ = creature("lizard")
    v, f = mesh.vertices, mesh.faces
    assert "boundary" in closed_surface_problems(v, f[1:])[0]
    assert any("inward" in p for p in closed_surface_problems(v, f[:, ::-1]))
    flipped = f.copy()
    flipped[0] = flipped[0, ::-1]
    assert any("orientation" in p for p in closed_surface_problems(v, flipped))
    extra = np.vstack([v, [[9.0, 9.0, 9.0]]])
    assert any("no face uses" in p for p in closed_surface_problems(extra, f))


def test_same_seed_gives_identical_arrays_and_other_seeds_differ():
    _, first, marks = creature("quadruped", seed=3)
    again_skeleton = creature_skeleton("quadruped", seed=3)
    again = creature_mesh(again_skeleton, DEMO_TRIANGLES)
    np.testing.assert_array_equal(first.vertices, again.vertices)
    np.testing.assert_array_equal(first.faces, again.faces)
    assert creature_landmarks("quadruped", again_skeleton, again) == marks
    frames = creature_frames("quadruped", "gallop", again_skeleton, again, marks, 6)
    np.testing.assert_array_equal(
        frames, creature_frames("quadruped", "gallop", again_skeleton, again, marks, 6))
    _, other, _ = creature("quadruped", seed=4)
    assert first.vertices.shape != other.vertices.shape or not np.allclose(
        first.vertices, other.vertices)


@pytest.mark.parametrize("kind", sorted(KINDS))
def test_triangle_count_lands_near_the_target(kind):
    skeleton = creature_skeleton(kind)
    assert abs(creature_mesh(skeleton, 20000).n_faces / 20000 - 1) < 0.15


def test_scaling_the_creature_scales_mesh_and_motion():
    _, small, _ = creature("bird")
    _, large, _ = creature("bird", size=1000.0)
    assert abs(large.n_faces / small.n_faces - 1) < 0.02
    extent = np.ptp(large.vertices, axis=0) / np.ptp(small.vertices, axis=0)
    np.testing.assert_allclose(extent, 1000.0, rtol=0.01)
    step = np.ptp(motion("bird", "flap", size=1000.0)) / np.ptp(motion("bird", "flap"))
    assert step == pytest.approx(1000.0, rel=0.01)


# --- motions --------------------------------------------------------------------------


ALL_MOTIONS = [(kind, name) for kind in sorted(KINDS) for name in motion_names(kind)]


@pytest.mark.parametrize("kind,name", ALL_MOTIONS)
def test_every_motion_has_its_frames_finite_and_starts_at_rest_when_it_should(kind, name):
    frames = motion(kind, name)
    _, mesh, _ = creature(kind)
    assert frames.shape == (24, mesh.n_vertices, 3)
    assert np.isfinite(frames).all()
    if name == "rest" or name in STARTS_AT_REST:
        np.testing.assert_allclose(frames[0], mesh.vertices, atol=1e-12)
    if name != "rest":
        assert np.abs(frames - mesh.vertices).max() > 1e-3


@pytest.mark.parametrize("kind,name", [(k, n) for k, n in ALL_MOTIONS
                                       if n not in ("rest", "morph")])
def test_looping_motions_close_the_loop_and_sample_one_cycle(kind, name):
    frames = motion(kind, name)
    steps = np.linalg.norm(np.diff(frames, axis=0), axis=2).max(axis=1)
    wrap = np.linalg.norm(frames[0] - frames[-1], axis=1).max()
    assert wrap <= 1.5 * steps.max()
    np.testing.assert_allclose(motion(kind, name, frames=48)[::2], frames, atol=1e-12)


def test_default_motion_is_the_kinds_first():
    np.testing.assert_array_equal(motion("lizard", "default"), motion("lizard", "tail_swing"))


def test_bird_flap_moves_wing_tips_far_more_than_the_body():
    _, _, marks = creature("bird")
    frames = motion("bird", "flap")
    body = max(travel(frames, marks[n]) for n in ("belly", "back", "head_top"))
    assert travel(frames, marks["wing_tip_left"]) > 8 * body
    assert travel(frames, marks["wing_tip_right"]) > 8 * body


def test_lizard_tail_swing_moves_the_tail_not_the_head():
    _, _, marks = creature("lizard")
    frames = motion("lizard", "tail_swing")
    assert travel(frames, marks["head_top"]) < 1e-9
    assert travel(frames, marks["tail_tip"]) > 0.3


def test_gallop_swings_feet_and_wave_moves_hands_but_not_feet():
    _, _, horse = creature("quadruped")
    gallop = motion("quadruped", "gallop")
    assert travel(gallop, horse["foot_front_left"]) > 3 * travel(gallop, horse["back"])
    _, _, warrior = creature("biped")
    wave = motion("biped", "wave")
    assert travel(wave, warrior["hand_left"]) > 0.5
    assert travel(wave, warrior["foot_left"]) < 1e-9


def test_monster_stomp_lifts_front_feet_and_breathe_swells_the_body():
    _, mesh, marks = creature("monster")
    stomp = motion("monster", "stomp")
    assert travel(stomp, marks["foot_front_left"]) > 4 * travel(stomp, marks["foot_back_left"])
    breathe = motion("monster", "breathe")
    girth = [np.linalg.norm(f[marks["belly"]] - f[marks["back"]]) for f in breathe]
    assert max(girth) > 1.03 * girth[0]


def test_morph_lengthens_the_neck_and_thickens_the_body_once():
    _, mesh, marks = creature("quadruped")
    frames = motion("quadruped", "morph")

    def span(f, a, b):
        return np.linalg.norm(f[marks[a]] - f[marks[b]])

    first, last = frames[0], frames[-1]
    assert span(last, "snout", "back") > 1.15 * span(first, "snout", "back")
    assert span(last, "belly", "back") > 1.15 * span(first, "belly", "back")
    sizes = [span(f, "snout", "back") for f in frames]
    assert np.all(np.diff(sizes) >= -1e-12)  # monotone: a morph, not a loop


@pytest.mark.parametrize("name,moved,still", [
    ("smile", ("mouth_left", "mouth_right"), ("brow_left", "back_of_head", "ear_left")),
    ("brow_raise", ("brow_left", "brow_right"), ("chin", "mouth_left", "back_of_head")),
    ("talk", ("chin",), ("brow_left", "head_top", "back_of_head")),
])
def test_head_expressions_move_their_region_smoothly_and_nothing_else(name, moved, still):
    _, mesh, marks = creature("head")
    frames = motion("head", name)
    for landmark in moved:
        assert travel(frames, marks[landmark]) > 0.02
    for landmark in still:
        assert travel(frames, marks[landmark]) == 0.0
    distance = np.linalg.norm(frames - mesh.vertices, axis=2).max(axis=0)
    moving = distance > 0
    assert moving.mean() < 0.3
    # Not a rigid patch: displacements fade continuously from the peak to zero.
    assert np.quantile(distance[moving], 0.1) < 0.2 * distance.max()


def test_regional_frames_falloff_by_hand():
    vertices = np.array([[0.0, 0, 0], [0.5, 0, 0], [2.0, 0, 0]])
    frames = regional_frames(vertices, np.zeros((1, 3)), np.array([1.0]),
                             np.array([[0.0, 1.0, 0.0]]), np.array([[0.0], [1.0]]))
    np.testing.assert_allclose(frames[0], vertices)
    np.testing.assert_allclose(frames[1, :, 1], [1.0, 0.75**3, 0.0])


# --- landmarks and markers ------------------------------------------------------------


def test_landmarks_sit_where_their_names_say():
    _, mesh, marks = creature("monster")
    v = mesh.vertices
    assert v[marks["wing_tip_left"], 2] > 1.0 and v[marks["wing_tip_right"], 2] < -1.0
    assert v[marks["head_top"], 1] == pytest.approx(v[:, 1].max(), abs=0.05)
    foot = v[marks["foot_front_left"]]
    assert foot[1] < 0.2 and foot[0] > 0.2 and foot[2] > 0.1
    assert v[marks["tail_tip"], 0] == pytest.approx(v[:, 0].min(), abs=0.05)
    assert 10 <= len(marks) <= 40 and len(set(marks.values())) == len(marks)


def test_landmark_markers_pair_the_shared_names_in_order():
    _, _, bird = creature("bird")
    _, _, monster = creature("monster")
    markers = landmark_markers(bird, monster)
    shared = sorted(set(bird) & set(monster))
    assert {"wing_tip_left", "wing_elbow_right", "tail_tip"} <= set(shared)
    assert "snout" not in shared  # the monster has a head top but no snout
    np.testing.assert_array_equal(markers, [[bird[n], monster[n]] for n in shared])
    assert markers.dtype == np.int64
    chosen = landmark_markers(bird, monster, ["wing_tip_left", "belly"])
    np.testing.assert_array_equal(chosen, [[bird["wing_tip_left"], monster["wing_tip_left"]],
                                           [bird["belly"], monster["belly"]]])


def test_landmark_markers_skip_reused_vertices_and_reject_missing_names():
    markers = landmark_markers({"a": 1, "b": 1, "c": 2}, {"a": 5, "b": 6, "c": 7})
    np.testing.assert_array_equal(markers, [[1, 5], [2, 7]])
    with pytest.raises(InvalidInput, match="'snout'.*not on the target"):
        landmark_markers({"snout": 1}, {"tail": 2}, ["snout"])
    with pytest.raises(InvalidInput, match="share no landmark"):
        landmark_markers({"snout": 1}, {"tail": 2})


def test_unknown_kind_and_foreign_motion_are_input_errors():
    with pytest.raises(InvalidInput, match="unknown creature kind 'dragon'"):
        creature_skeleton("dragon")
    skeleton, mesh, marks = creature("bird")
    with pytest.raises(InvalidInput, match="a bird has no motion 'gallop'"):
        creature_frames("bird", "gallop", skeleton, mesh, marks, 4)


# --- nodes ----------------------------------------------------------------------------


def test_creature_nodes_run_in_a_graph_and_their_outputs_hash(tmp_path):
    g = Graph()
    bird = g.add("bird", "creature", kind="bird", frames=6, triangles=3000)
    monster = g.add("monster", "creature", kind="monster", motion="rest", frames=2,
                    triangles=3000)
    g.add("markers", "creature_markers", source=bird["landmarks"], target=monster["landmarks"])
    g.add("wrong", "creature", kind="bird", motion="gallop", frames=2, triangles=3000)
    result = Session(g, cache_dir=False).run()
    assert result.statuses["markers"] == "computed"
    animation = result["bird.animation"]
    assert animation.n_frames == 6 and animation.fps == 24.0
    assert animation.reference is result["bird.mesh"] or np.array_equal(
        animation.reference.vertices, result["bird.mesh"].vertices)
    np.testing.assert_array_equal(
        result["markers"],
        landmark_markers(result["bird.landmarks"], result["monster.landmarks"]))
    assert result.statuses["wrong"] == "failed" and result.failures[0].bad_input
    for value in (animation, result["bird.landmarks"], result["markers"]):
        assert content_hash(value)
    cached = Graph()
    cached.add("bird", "creature", kind="bird", frames=6, triangles=3000)
    Session(cached, cache_dir=tmp_path).run()
    again = Session(cached.copy(), cache_dir=tmp_path).run()
    assert again.statuses["bird"] == "cached"
    np.testing.assert_array_equal(again["bird.animation"].frames, animation.frames)
    assert again["bird.landmarks"] == result["bird.landmarks"]
