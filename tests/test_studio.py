"""The studio (issue 7): picking, brushing, colouring and scribble edits without a browser,
then, when Playwright and Debian's chromium are there, the web app in a headless browser."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import networkx as nx
import numpy as np
import pytest

from animsynth.apps.studio import (
    StudioModel,
    View,
    brush_faces,
    compact,
    face_centroids,
    face_groups,
    heat_labels,
    inside_folder,
    label_colour,
    layer_frame,
    layer_labels,
    nearest_corner,
    painted,
    part_labels,
    pick_face,
    quaternion_matrix,
    rectangle_faces,
    relative,
    result_ref,
    screen_turn,
    scribble_changes,
    scribble_nodes,
    stroke_faces,
)
from animsynth.apps.studio.picking import JOIN_RADII, swept_faces
from animsynth.graph import load_graph
from animsynth.graph.model import OutputRef
from animsynth.nodes.formats import read_animation
from animsynth.runtime.cli import build_parser, load_plugins
from animsynth.runtime.session import Session

MONSTER = Path(__file__).resolve().parents[1] / "graphs" / "monster.json"
CHROMIUM = Path("/usr/bin/chromium")
DOCS = Path(__file__).resolve().parents[1] / "docs"  # the README's studio pictures


def grid(n: int = 4) -> tuple[np.ndarray, np.ndarray]:
    """An n x n grid of unit squares in the z = 0 plane, two triangles a square."""
    xs, ys = np.meshgrid(np.arange(n + 1.0), np.arange(n + 1.0), indexing="ij")
    vertices = np.column_stack([xs.ravel(), ys.ravel(), np.zeros(xs.size)])
    faces = []
    for i in range(n):
        for j in range(n):
            a, b = i * (n + 1) + j, (i + 1) * (n + 1) + j
            faces += [[a, b, b + 1], [a, b + 1, a + 1]]
    return vertices, np.array(faces)


# -- pure logic ---------------------------------------------------------------------------

def test_a_ray_picks_the_face_under_it_from_either_side():
    vertices, faces = grid()
    centre = face_centroids(vertices, faces)[13]
    for side in (1.0, -1.0):
        hit = pick_face(vertices, faces, centre + [0, 0, 2 * side], [0, 0, -3 * side])
        assert hit.face == 13
        np.testing.assert_allclose(hit.point, centre, atol=1e-12)
        assert hit.distance == pytest.approx(2.0)
    # In any units: a mesh a millionth (or a million times) the size picks the same face.
    for scale in (1e-6, 1e6):
        hit = pick_face(vertices * scale, faces, (centre + [0, 0, 2]) * scale, [0, 0, -1])
        assert hit is not None and hit.face == 13


def test_the_nearest_of_two_stacked_faces_is_picked():
    vertices, faces = grid(1)
    lifted = np.vstack([vertices, vertices + [0, 0, 1]])
    stacked = np.vstack([faces, faces + len(vertices)])
    hit = pick_face(lifted, stacked, [0.2, 0.7, 5], [0, 0, -1])
    assert hit.face == 3 and hit.point[2] == pytest.approx(1.0)


@pytest.mark.parametrize("origin, direction", [
    ([0.5, 0.5, 1], [0, 0, 1]),        # pointing away
    ([9, 9, 1], [0, 0, -1]),           # beside the mesh
    ([0.5, 0.5, 1], [0, 0, 0]),        # no direction
    ([np.nan, 0, 1], [0, 0, -1]),      # malformed
])
def test_a_ray_that_misses_picks_nothing(origin, direction):
    vertices, faces = grid()
    assert pick_face(vertices, faces, origin, direction) is None


def test_the_brush_takes_the_faces_whose_centroid_is_within_its_radius():
    vertices, faces = grid()
    centroids = face_centroids(vertices, faces)
    brushed = brush_faces(vertices, faces, [2, 2, 0], 1.0)
    expected = np.flatnonzero(np.linalg.norm(centroids - [2, 2, 0], axis=1) <= 1.0)
    np.testing.assert_array_equal(brushed, expected)
    assert len(brushed) == 8  # the two triangles of each square around the corner (2, 2)
    assert len(brush_faces(vertices, faces, [2, 2, 0], 0.1)) == 0


def test_paint_adds_erase_removes_and_the_scribble_becomes_a_face_list():
    mask = np.array([True, True, False, False, False])
    np.testing.assert_array_equal(painted(mask, np.array([2, 3]), erase=False), [1, 1, 1, 1, 0])
    np.testing.assert_array_equal(painted(mask, np.array([0, 4]), erase=True), [0, 1, 0, 0, 0])
    assert scribble_changes({"spheres": [[0, 0, 0, 1]]}, mask) == {"faces": [0, 1], "spheres": []}
    assert scribble_changes({"faces": [0, 1]}, mask) == {}


def test_layers_colour_their_faces_later_ones_on_top():
    labels = layer_labels(5, [np.array([1, 1, 0, 0, 0], bool), np.array([0, 1, 1, 0, 0], bool)])
    np.testing.assert_array_equal(labels, [0, 1, 1, -1, -1])
    groups = face_groups(labels)
    assert {k: list(v) for k, v in groups.items()} == {-1: [3, 4], 0: [0], 1: [1, 2]}
    np.testing.assert_array_equal(heat_labels(np.array([0.0, 0.5, 1.0, np.nan, 2.0]), 4),
                                  [0, 2, 3, 0, 3])


def looking_down(height: float = 10.0) -> View:
    """A camera above the grid's centre looking straight down (-z), x to the right,
    world +y up the screen (OpenCV frame: camera y is world -y)."""
    return View(np.array([2.0, 2.0, height]), np.diag([1.0, -1.0, -1.0]), np.radians(40), 1.0)


def test_a_rectangle_takes_the_front_facing_faces_whose_centroids_fall_inside():
    vertices, faces = grid()
    view = looking_down()
    (low, high), _ = view.project(np.array([[1.0, 3.0, 0.0], [3.0, 1.0, 0.0]]))
    taken = rectangle_faces(vertices, faces, view, high, low)  # corners in either order
    centroids = face_centroids(vertices, faces)
    inside = np.all((centroids[:, :2] >= 1) & (centroids[:, :2] <= 3), axis=1)
    np.testing.assert_array_equal(taken, np.flatnonzero(inside))
    assert len(taken) == 8  # the four unit squares of [1, 3] x [1, 3], two triangles each
    # From below the same faces turn their backs to the camera: none is taken.
    below = View(np.array([2.0, 2.0, -10.0]), np.diag([1.0, 1.0, 1.0]), np.radians(40), 1.0)
    (low, high), _ = below.project(np.array([[1.0, 1.0, 0.0], [3.0, 3.0, 0.0]]))
    assert len(rectangle_faces(vertices, faces, below, low, high)) == 0
    # Behind the camera nothing projects, even inside the rectangle's screen area.
    assert len(rectangle_faces(vertices, faces, looking_down(-1.0), [0, 0], [1, 1])) == 0


def test_a_rectangle_leaves_the_faces_hidden_behind_nearer_ones():
    back, back_faces = grid(8)
    front, front_faces = grid(8)
    # A smaller grid one unit nearer the camera, over the lower-left quarter of the first.
    front = front * [0.5, 0.5, 0.0] + [0.0, 0.0, 1.0]
    vertices = np.vstack([back, front])
    faces = np.vstack([back_faces, front_faces + len(back)])
    view = View(np.array([4.0, 4.0, 14.0]), np.diag([1.0, -1.0, -1.0]), np.radians(40), 1.0)
    taken = rectangle_faces(vertices, faces, view, [0, 0], [1, 1])
    centroids = face_centroids(vertices, faces)
    is_front = np.arange(len(faces)) >= len(back_faces)
    covered = ~is_front & np.all(centroids[:, :2] < 4.0, axis=1)
    assert set(np.flatnonzero(is_front)) <= set(taken)
    assert not set(np.flatnonzero(covered)) & set(taken)
    # Every back face outside the covered quarter, away from its edges, is taken.
    clear = ~is_front & np.any(centroids[:, :2] > 4.5, axis=1)
    assert set(np.flatnonzero(clear)) <= set(taken)


def test_a_view_ray_passes_through_the_point_it_projects():
    view = View(np.array([0.3, 1.0, 4.0]), quaternion_matrix([0.1, 0.98, 0.05, 0.1]),
                np.radians(50), 1.6)
    point = np.array([[0.2, -0.4, 0.5]])
    screen, depth = view.project(point)
    origin, direction = view.ray(screen[0])
    along = origin + depth[0] / (direction @ view.rotation[:, 2]) * direction
    np.testing.assert_allclose(along, point[0], atol=1e-12)
    pose_view = view.pose_view()  # right, up, towards the viewer: a rotation too
    np.testing.assert_allclose(pose_view.T @ pose_view, np.eye(3), atol=1e-12)
    assert np.linalg.det(pose_view) == pytest.approx(1.0)


def test_a_stroke_is_a_dab_where_each_ray_hits_and_the_faces_hit():
    vertices, faces = grid()
    centroids = face_centroids(vertices, faces)
    rays = [(centroids[0] + [0, 0, 1], [0, 0, -1]), (centroids[31] + [0, 0, 1], [0, 0, -1]),
            ([9, 9, 1], [0, 0, -1])]  # the last misses
    gap = np.linalg.norm(centroids[31] - centroids[0])  # 4.7, corner to corner
    # Dabs farther apart than JOIN_RADII radii stay apart ...
    radius = 0.9 * gap / JOIN_RADII
    apart = np.union1d(brush_faces(vertices, faces, centroids[0], radius),
                       brush_faces(vertices, faces, centroids[31], radius))
    np.testing.assert_array_equal(stroke_faces(vertices, faces, rays, radius), apart)
    # ... nearer ones are joined by the brush swept along the diagonal between them.
    radius = 1.1 * gap / JOIN_RADII
    joined = stroke_faces(vertices, faces, rays, radius)
    np.testing.assert_array_equal(joined, swept_faces(vertices, faces, centroids[0], centroids[31],
                                                      radius))
    diagonal = [faces_i for faces_i in range(len(faces))
                if abs(centroids[faces_i, 0] - centroids[faces_i, 1]) < 0.5]
    assert set(diagonal) <= set(joined) and len(joined) < len(faces)
    np.testing.assert_array_equal(stroke_faces(vertices, faces, rays, 1e-6), [0, 31])
    assert len(stroke_faces(vertices, faces, rays[2:], 0.8)) == 0
    hit = pick_face(vertices, faces, [0.9, 0.2, 1], [0, 0, -1])
    assert nearest_corner(vertices, faces, hit) == 5  # the vertex (1, 0, 0)


@pytest.mark.parametrize("end, aspect, degrees", [
    ((0.5, 0.4), 1.0, 90.0),     # right to up: a quarter turn counter-clockwise
    ((0.5, 0.6), 1.0, -90.0),    # right to down: clockwise
    ((0.4, 0.5), 1.0, -180.0),   # half a turn either way
    ((0.6, 0.4), 2.0, 26.565),   # a wide canvas: screen x counts double
])
def test_a_pose_drag_turns_by_the_angle_swept_about_the_parts_centre(end, aspect, degrees):
    assert screen_turn((0.5, 0.5), (0.6, 0.5), end, aspect) == pytest.approx(degrees, abs=1e-3)


def test_parts_get_palette_labels_and_sub_meshes_carry_only_their_vertices():
    np.testing.assert_array_equal(part_labels(np.array([-1, 0, 3, 12, -1])), [-1, 0, 3, 3, -1])
    np.testing.assert_allclose(relative(np.array([0.0, 0.05, 0.2]), 100.0), [0, 0.25, 1])
    np.testing.assert_allclose(relative(np.arange(101.0)), np.minimum(np.arange(101) / 95, 1))
    np.testing.assert_array_equal(relative(np.zeros(3)), np.zeros(3))
    assert label_colour("partitions", -1) == label_colour("indicator", -1)  # plain grey
    assert label_colour("indicator", 0)[2] > label_colour("indicator", 0)[0]  # stiff is blue
    assert label_colour("indicator", 7)[0] > label_colour("indicator", 7)[2]  # flexible is red
    _, faces = grid(2)
    used, local = compact(faces[[3, 4]])
    np.testing.assert_array_equal(used[local], faces[[3, 4]])
    assert len(used) == len(np.unique(faces[[3, 4]]))


@pytest.mark.parametrize("frame, start, speed, wrap, shown", [
    (0, 0, 1.0, "clamp", 0), (5, 0, 1.0, "clamp", 5), (30, 0, 1.0, "clamp", 9),
    (3, 5, 1.0, "clamp", 0), (7, 5, 1.0, "clamp", 2), (3, 0, 2.0, "clamp", 6),
    (3, 0, 0.5, "clamp", 1), (12, 0, 1.0, "loop", 2)])
def test_a_source_plays_the_frame_its_layer_timing_shows(frame, start, speed, wrap, shown):
    assert layer_frame(frame, 10, start, speed, wrap) == shown


def test_files_stay_inside_the_graph_folder(tmp_path):
    assert inside_folder(tmp_path, "mine.json") == (tmp_path / "mine.json").resolve()
    for name in ("../mine.json", "/etc/mine.json", "sub/../../mine.json", "mine.txt"):
        with pytest.raises(ValueError):
            inside_folder(tmp_path, name)
    (tmp_path / "out").symlink_to("/tmp")
    with pytest.raises(ValueError):
        inside_folder(tmp_path, "out/mine.json")


def test_the_studio_command_listens_on_this_machine_by_default():
    args = build_parser().parse_args(["studio", "g.json"])
    assert (args.host, args.port) == ("127.0.0.1", 8080)


def test_the_studio_keeps_its_cache_in_the_graphs_folder(tmp_path, monkeypatch):
    pytest.importorskip("viser")
    import animsynth.apps.studio as studio_package
    from animsynth.runtime import cli

    class Served:  # stands in for the app: the session is what is looked at
        port = 0
        stopped = type("Event", (), {"wait": staticmethod(lambda: None)})()

        def stop(self) -> None:
            pass

    sessions = []
    monkeypatch.setattr(studio_package, "serve",
                        lambda session, *args: sessions.append(session) or Served())
    monkeypatch.setenv("ANIMSYNTH_CACHE", str(tmp_path / "elsewhere"))
    shutil.copy(MONSTER, tmp_path / "monster.json")
    assert cli.main(["studio", str(tmp_path / "monster.json")]) == 0
    assert sessions[0].disk.root == tmp_path / cli.STUDIO_CACHE


# -- on the demo graph --------------------------------------------------------------------

@pytest.fixture(scope="module")
def studio(tmp_path_factory):
    """A studio model over a copy of monster.json, run once (about 3 s)."""
    load_plugins()
    folder = tmp_path_factory.mktemp("studio")
    shutil.copy(MONSTER, folder / "monster.json")
    model = StudioModel(Session(load_graph(folder / "monster.json"), cache_dir=False))
    model.run()
    return model


def ray_onto(model: StudioModel, face: int) -> tuple[np.ndarray, np.ndarray]:
    """A ray that arrives at a face's centroid along its normal, from just outside."""
    mesh = model.target_mesh()
    a, b, c = mesh.vertices[mesh.faces[face]]
    normal = np.cross(b - a, c - a)
    normal /= np.linalg.norm(normal)
    centre = (a + b + c) / 3
    return centre + 1e-3 * normal, -normal


def test_the_studio_finds_the_layers_the_target_and_the_result(studio):
    assert scribble_nodes(studio.graph) == ["wings_scribble", "legs_scribble", "arms_scribble"]
    assert studio.mesh_ref == "monster.mesh" and result_ref(studio.graph) == "animation.animation"
    chain = studio.chains["legs_scribble"]
    assert (chain.selection, chain.weights) == ("legs_selection.selection", "legs_weights.weights")
    assert (chain.layer_node, chain.source, chain.markers) == ("legs", "legs_source", "legs_markers")
    assert not {"save_npz", "filmstrip", "movie"} & set(studio.targets())
    labels = studio.labels("scribbles", "wings_scribble")
    assert set(np.unique(labels)) == {-1, 0, 1, 2}


def test_an_edit_changes_only_its_scribble_and_recomputes_only_downstream(studio):
    before = {node_id: spec.to_json() for node_id, spec in studio.graph.nodes.items()}
    frames_before = studio.animation().frames.copy()
    mesh = studio.target_mesh()
    wing = np.flatnonzero(studio.value("wings_scribble"))
    # The scribbled face nearest the centre of the left wing's sphere in monster.json.
    face = int(wing[np.argmin(np.linalg.norm(
        face_centroids(mesh.vertices, mesh.faces[wing]) - [-0.1, 1.55, 0.85], axis=1))])
    origin, direction = ray_onto(studio, face)
    edit = studio.paint("wings_scribble", origin, direction, radius=0.8, erase=True)

    assert face in edit.faces
    assert not studio.value("wings_scribble")[edit.faces].any()
    changed = [n for n, spec in studio.graph.nodes.items() if spec.to_json() != before[n]]
    assert changed == ["wings_scribble"]
    computed = {n for n, s in edit.result.statuses.items() if s == "computed"}
    downstream = nx.descendants(studio.graph.dag, "wings_scribble") | {"wings_scribble"}
    assert "wings_scribble" in computed and "animation" in computed
    assert computed <= downstream
    assert edit.result.statuses["legs_weights"] == "cached"
    assert not np.allclose(studio.animation().frames, frames_before)


def test_a_saved_graph_loads_with_the_edit(studio):
    path = studio.save("edited.json")
    assert path.parent == Path(studio.graph.base_dir).resolve()
    saved = json.loads(path.read_text())["nodes"]["wings_scribble"]["params"]
    assert saved == studio.graph.nodes["wings_scribble"].params  # edited or not
    assert load_graph(path) == studio.graph
    with pytest.raises(ValueError):
        studio.save("../escaped.json")


def test_malformed_edits_are_rejected_and_leave_the_graph_alone(studio):
    before = studio.graph.to_json()
    for layer, radius in (("no_such_layer", 0.1), ("legs_scribble", -1.0),
                          ("legs_scribble", float("nan")), ("legs_scribble", "big")):
        with pytest.raises(ValueError):
            studio.paint(layer, [0, 0, 5], [0, 0, -1], radius)
    assert studio.paint("legs_scribble", [0, 50, 0], [0, 1, 0], 0.1) is None  # a miss
    assert studio.graph.to_json() == before


def computed(edit) -> set[str]:
    """The nodes the run after an edit computed."""
    return {n for n, status in edit.result.statuses.items() if status == "computed"}


def largest_part(model: StudioModel, layer: str) -> np.ndarray:
    """The faces of the largest stiff part of a layer's partition."""
    parts = model.value(model.chains[layer].partition).parts
    return np.flatnonzero(parts == np.bincount(parts[parts >= 0]).argmax())


def test_paint_faces_marks_exactly_those_faces_and_erase_takes_them_back(studio):
    part = largest_part(studio, "legs_scribble")
    unmarked = part[~studio.value("legs_scribble")[part]]
    edit = studio.paint_faces("legs_scribble", unmarked)
    assert studio.value("legs_scribble")[part].all()
    np.testing.assert_array_equal(edit.faces, unmarked)
    assert computed(edit) <= nx.descendants(studio.graph.dag, "legs_scribble") | {"legs_scribble"}
    assert studio.paint_faces("legs_scribble", unmarked).result is None  # nothing to change
    studio.paint_faces("legs_scribble", unmarked, erase=True)
    assert not studio.value("legs_scribble")[unmarked].any()
    for bad in ([len(studio.target_mesh().faces)], [-1], [0.5], [[1, 2]], ["3"]):
        with pytest.raises(ValueError):
            studio.paint_faces("legs_scribble", np.array(bad))


def test_a_rectangle_or_a_stroke_paints_what_it_covers_on_the_target(studio):
    mesh = studio.target_mesh()
    # From the front (+z), the camera's y pointing down the screen.
    view = View(np.array([0.0, 1.0, 6.0]), np.diag([1.0, -1.0, -1.0]), np.radians(40), 1.5)
    corners = ([0.45, 0.45], [0.55, 0.55])
    expected = rectangle_faces(mesh.vertices, mesh.faces, view, *corners)
    assert 0 < len(expected) < len(mesh.faces) / 4
    edit = studio.paint_rectangle("arms_scribble", view, *corners)
    np.testing.assert_array_equal(edit.faces, expected)
    assert studio.value("arms_scribble")[expected].all()
    studio.paint_rectangle("arms_scribble", view, *corners, erase=True)
    assert not studio.value("arms_scribble")[expected].any()
    assert studio.paint_rectangle("arms_scribble", view, [0, 0], [0.01, 0.01]) is None

    rays = [ray_onto(studio, face) for face in expected[:3]]
    stroke = studio.paint_stroke("arms_scribble", rays, 0.05)
    np.testing.assert_array_equal(stroke.faces, stroke_faces(mesh.vertices, mesh.faces, rays, 0.05))
    assert studio.value("arms_scribble")[expected[:3]].all()
    studio.paint_faces("arms_scribble", stroke.faces, erase=True)


def test_the_indicator_and_partition_overlays_follow_the_layers_partition(studio):
    partition = studio.value(studio.chains["legs_scribble"].partition)
    np.testing.assert_array_equal(studio.labels("indicator", "legs_scribble"),
                                  heat_labels(relative(partition.flexibility)))
    parts = studio.labels("partitions", "legs_scribble")
    np.testing.assert_array_equal(parts < 0, partition.parts < 0)
    # Faces of one stiff part share a colour; the flexible ones are plain.
    part = largest_part(studio, "legs_scribble")
    assert len(np.unique(parts[part])) == 1 and parts[part][0] >= 0
    assert (studio.labels("none", "legs_scribble") == -1).all()
    with pytest.raises(ValueError):
        studio.labels("sparkles", "legs_scribble")


def test_the_selection_and_weights_overlays_show_the_layers_values(studio):
    chain = studio.chains["legs_scribble"]
    selection = np.asarray(studio.value(chain.selection), dtype=bool)
    assert selection.any() and not selection.all()
    np.testing.assert_array_equal(studio.labels("selection", "legs_scribble"),
                                  np.where(selection, studio.layers.index("legs_scribble"), -1))
    weights = studio.value(chain.weights)
    labels = studio.labels("weights", "legs_scribble")
    np.testing.assert_array_equal(labels, heat_labels(weights))
    assert labels.min() == 0 and labels.max() == 7  # 0 and 1 both occur: the map spans its colours


def test_sources_play_with_their_layer_and_show_their_indicator(studio):
    source = studio.source_animation("wings_scribble")
    assert source.reference.n_faces == len(studio.source_indicator("wings_scribble"))
    assert studio.source_frame("wings_scribble", 7) == min(7, source.n_frames - 1)
    assert set(studio.source_candidates()) >= {"monster", "wings_source", "legs_source"}
    # With a later start and half speed, the source shows what the blend node plays.
    settings = studio.layer_settings("wings_scribble")
    studio.set_layer("wings_scribble", start=3, speed=0.5)
    try:
        for frame in (0, 3, 8, 40):
            assert studio.source_frame("wings_scribble", frame) == layer_frame(
                frame, source.n_frames, 3, 0.5, studio.param("wings", "wrap"))
        assert studio.source_frame("wings_scribble", 8) == 2
    finally:
        studio.set_layer("wings_scribble", start=settings["start"], speed=settings["speed"])


def test_an_edit_whose_run_fails_is_undone(studio, monkeypatch):
    from animsynth.graph import registry
    from animsynth.nodes.kernels.errors import InvalidInput

    before = studio.graph.to_json()
    frames = studio.animation().frames.copy()

    def failing(self, ctx, **inputs):
        raise InvalidInput("this selection cannot be made")

    monkeypatch.setattr(registry.get("select"), "compute", failing)
    part = largest_part(studio, "arms_scribble")
    with pytest.raises(ValueError, match="undone"):
        studio.paint_faces("arms_scribble", part, erase=bool(studio.value("arms_scribble")[part[0]]))
    assert studio.graph.to_json() == before
    np.testing.assert_array_equal(studio.animation().frames, frames)


def test_a_marker_edit_changes_only_the_markers_node_and_what_is_downstream(studio):
    before = {n: spec.to_json() for n, spec in studio.graph.nodes.items()}
    frames_before = studio.animation().frames.copy()
    pairs = studio.markers("wings_scribble")
    edit = studio.add_marker("wings_scribble", 10, 20)
    changed = [n for n, spec in studio.graph.nodes.items() if spec.to_json() != before[n]]
    assert changed == ["wings_markers"] and edit.node_id == "wings_markers"
    # The creature_markers node became a load_markers node holding the same pairs and the new one.
    spec = studio.graph.nodes["wings_markers"]
    assert spec.type == "load_markers" and spec.params["pairs"] == [*pairs.tolist(), [10, 20]]
    assert "wings_warp" in computed(edit)
    assert computed(edit) <= nx.descendants(studio.graph.dag, "wings_markers") | {"wings_markers"}
    assert not np.allclose(studio.animation().frames, frames_before)
    studio.remove_marker("wings_scribble", len(pairs))
    np.testing.assert_array_equal(studio.markers("wings_scribble"), pairs)
    np.testing.assert_array_equal(studio.animation().frames, frames_before)
    n_source = studio.source_animation("wings_scribble").reference.n_vertices
    for bad in ((n_source, 0), (0, -1), (1.5, 2), ("1", 2)):
        with pytest.raises(ValueError):
            studio.add_marker("wings_scribble", *bad)
    with pytest.raises(ValueError):
        studio.remove_marker("wings_scribble", len(pairs))


def test_a_new_layer_changes_the_animation_where_it_is_scribbled_and_goes_without_a_trace(studio):
    before = studio.graph.to_json()
    frames_before = studio.animation().frames.copy()
    legs = np.flatnonzero(studio.value("legs_scribble"))
    edit = studio.add_layer("legs_source", faces=legs.tolist())

    layer = edit.node_id
    assert studio.layers[-1] == f"{layer}_scribble"
    assert studio.graph.nodes["animation"].inputs["gradients"] == layer
    assert studio.graph.nodes[layer].inputs["base"] == "arms"
    # Only the new nodes and the transfer computed; the new chain's source-side nodes
    # have the recipes of the legs layer's, so they came from the cache.
    assert computed(edit) <= set(edit.changes["added"]) | {"animation"}
    assert "legs_warp" not in computed(edit) and "animation" in computed(edit)
    mesh = studio.target_mesh()
    moved = np.linalg.norm(studio.animation().frames - frames_before, axis=2).max(axis=0)
    scribbled = np.zeros(len(mesh.vertices), dtype=bool)
    scribbled[mesh.faces[legs]] = True
    assert moved[scribbled].mean() > 10 * moved[~scribbled].mean() > 0

    retimed = studio.set_layer(f"{layer}_scribble", mode="compound", start=4, speed=2.0)
    assert studio.layer_settings(f"{layer}_scribble") == {"mode": "compound", "start": 4,
                                                         "speed": 2.0}
    assert computed(retimed) <= {layer, "animation"}
    for bad in ({"start": -1}, {"speed": 0.0}, {"mode": "overlay"}, {"speed": "fast"}):
        with pytest.raises(ValueError):
            studio.set_layer(f"{layer}_scribble", **bad)

    studio.remove_layer(f"{layer}_scribble")
    assert studio.graph.to_json() == before
    np.testing.assert_array_equal(studio.animation().frames, frames_before)
    for bad in ({"kind": "dragon"}, "no_such_node", "animation"):
        with pytest.raises(ValueError):
            studio.add_layer(bad)
    with pytest.raises(ValueError):
        studio.add_layer("legs_source", mode="overlay")
    assert studio.graph.to_json() == before


def test_removing_a_layer_gives_the_graph_and_animation_without_it(tmp_path):
    load_plugins()
    shutil.copy(MONSTER, tmp_path / "monster.json")
    model = StudioModel(Session(load_graph(tmp_path / "monster.json"), cache_dir=False))
    model.run()
    edit = model.remove_layer("arms_scribble")

    by_hand = load_graph(tmp_path / "monster.json")
    by_hand.nodes = {n: s for n, s in by_hand.nodes.items() if not n.startswith("arms")}
    by_hand.nodes["animation"].inputs["gradients"] = "legs"
    assert model.graph == by_hand
    assert sorted(edit.changes["removed"]) == sorted(n for n in load_graph(tmp_path / "monster.json")
                                                     .nodes if n.startswith("arms"))
    assert model.layers == ["wings_scribble", "legs_scribble"]
    expected = Session(by_hand, cache_dir=False).run(["animation"])["animation"]
    np.testing.assert_allclose(model.animation().frames, expected.frames, atol=1e-12)


def test_pose_preview_resolves_one_frame_and_commit_makes_it_the_result(studio):
    part = largest_part(studio, "legs_scribble")
    frame = 5
    shown = studio.animation().frames[frame].copy()
    first = studio.preview_pose("legs_scribble", int(part[0]), 20.0, frame=frame)
    view = quaternion_matrix([0.9, 0.1, 0.4, 0.0])
    studio.preview_pose("legs_scribble", int(part[0]), 25.0, view, frame=frame)
    again = studio.preview_pose("legs_scribble", int(part[-1]), 30.0, view, frame=frame)
    # Same part, new angle: only the pose and the one-frame transfer recompute.
    run, _ = studio.last_preview
    assert {n for n, s in run.statuses.items() if s == "computed"} == {
        "studio_pose_rotations", "studio_pose_frame"}
    assert not np.allclose(first, shown) and not np.allclose(again, first)
    np.testing.assert_array_equal(studio.animation().frames[frame], shown)  # not yet the result

    edit = studio.commit_pose("legs_scribble", int(part[-1]), 30.0, view, frame=frame)
    assert edit.node_id == "legs_pose"
    assert studio.graph.nodes["animation"].inputs["rotations"] == "legs_pose"
    assert {"legs_pose_part", "legs_pose_selection", "legs_pose_weights"} <= set(studio.graph.nodes)
    assert not [n for n in studio.graph.nodes if n.startswith("studio_")]
    np.testing.assert_allclose(studio.animation().frames[frame], again, atol=1e-9)
    np.testing.assert_array_equal(edit.faces, part)
    assert studio.layers == ["wings_scribble", "legs_scribble", "arms_scribble"]


def test_malformed_pose_edits_are_rejected_and_leave_the_result_alone(studio):
    before = studio.saved_graph().to_json()
    flexible = int(np.flatnonzero(studio.value(studio.chains["legs_scribble"].partition).parts < 0)[0])
    part = largest_part(studio, "legs_scribble")
    for args in (("legs_scribble", flexible, 10.0), ("nope", int(part[0]), 10.0),
                 ("legs_scribble", int(part[0]), float("inf")), ("legs_scribble", int(part[0]), "x"),
                 ("legs_scribble", -1, 10.0), ("legs_scribble", int(part[0]), 10.0, np.eye(3) * 2),
                 ("legs_scribble", int(part[0]), 10.0, None, 10**6),
                 ("legs_scribble", int(part[0]), 1e6)):  # finite, beyond the pose node's range
        with pytest.raises(ValueError):
            studio.preview_pose(*args)
        # Nothing of a refused preview stays behind to break the next run.
        assert studio.graph.to_json() == before
    assert studio.saved_graph().to_json() == before
    # ... and the studio goes on editing (faces not yet scribbled, taken back after).
    mask = np.asarray(studio.value("legs_scribble"), dtype=bool).copy()
    fresh = part[~mask[part]][:3]
    assert studio.paint_faces("legs_scribble", fresh).result.ok
    studio.paint_faces("legs_scribble", fresh, erase=True)
    np.testing.assert_array_equal(studio.value("legs_scribble"), mask)


def test_a_previewed_pose_is_not_saved(studio, tmp_path):
    part = largest_part(studio, "legs_scribble")
    studio.preview_pose("legs_scribble", int(part[0]), 15.0)
    assert any(node.startswith("studio_") for node in studio.graph.nodes)
    saved = json.loads(studio.save("previewed.json").read_text())
    assert not any(node.startswith("studio_") for node in saved["nodes"])
    studio.discard_pose()
    assert not any(node.startswith("studio_") for node in studio.graph.nodes)


def test_the_graph_is_saved_only_directly_in_its_folder(studio):
    # Its relative file paths would point elsewhere from a subfolder.
    for name in ("sub/edited.json", "../edited.json", "edited.txt"):
        with pytest.raises(ValueError):
            studio.save(name)


def test_export_writes_the_result_inside_the_graph_folder_only(studio):
    edit = studio.export("out/studio.npz")
    written = read_animation(edit.node_id)
    np.testing.assert_allclose(written.frames, studio.animation().frames, atol=1e-5)
    assert Path(edit.node_id).parent == Path(studio.graph.base_dir).resolve() / "out"
    assert "studio_export" not in studio.graph.nodes
    for name in ("../escaped.glb", "/tmp/escaped.npz", "out/studio.obj", "graph.json"):
        with pytest.raises(ValueError):
            studio.export(name)


def test_the_studio_reads_the_bench_scenario():
    from animsynth.apps.bench import scenario

    load_plugins()
    graph, _, _ = scenario("dino", Path("/nonexistent"))
    model = StudioModel(Session(graph, cache_dir=False))
    assert model.result_ref == "transfer.animation"  # not the one-frame posed_frame
    assert model.layers == ["legs_scribble"] and model.mesh_ref == "target.mesh"
    chain = model.chains["legs_scribble"]
    assert (chain.layer_node, chain.source, chain.markers, chain.partition) == (
        "legs", "source", "markers", "legs_partition")
    with pytest.raises(ValueError):
        model.remove_layer("legs_scribble")  # the transfer reads it and it has no base


def test_a_graph_saved_from_the_studio_runs_to_the_animation_it_showed(studio, tmp_path):
    path = studio.save("shown.json")
    report = tmp_path / "report.json"
    run = subprocess.run([sys.executable, "-m", "animsynth.runtime.cli", "run", str(path),
                          "--no-cache", "-q", "--report", str(report)],
                         capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stderr
    written = read_animation(Path(path).parent / "out" / "monster.npz")
    # The saved file holds float32, as every writer does.
    np.testing.assert_allclose(written.frames, studio.animation().frames, atol=1e-5)


# -- in a real browser --------------------------------------------------------------------

CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync", "--no-first-run"]


def to_pixels(camera, point: np.ndarray) -> tuple[float, float]:
    """Where a world point appears on a client's canvas, from the camera the client reported
    (viser's camera frame is OpenCV's: x right, y down, z forward; fov is vertical)."""
    from viser.transforms import SO3

    local = SO3(np.asarray(camera.wxyz)).as_matrix().T @ (point - np.asarray(camera.position))
    focal = camera.image_height / 2 / np.tan(camera.fov / 2)
    return (camera.image_width / 2 + focal * local[0] / local[2],
            camera.image_height / 2 + focal * local[1] / local[2])


def wait_for(condition, seconds: float = 300.0) -> bool:
    """Poll a condition until it holds; ``seconds`` is a watchdog for a test that would
    otherwise hang, generous so that a busy machine only makes the test slower."""
    import time

    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        if condition():
            return True
        time.sleep(0.1)
    return False


@pytest.fixture
def browser_page():
    """A page of Debian's chromium driven by Playwright; skips when either is missing."""
    playwright_api = pytest.importorskip("playwright.sync_api", reason="Playwright is not installed "
                                         "(pip install playwright; no browser download needed)")
    pytest.importorskip("viser", reason="viser is not installed (pip install viser)")
    if not CHROMIUM.is_file():
        pytest.skip(f"no chromium at {CHROMIUM} (apt-get install -y chromium)")
    with playwright_api.sync_playwright() as playwright:
        browser = playwright.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_ARGS)
        try:
            page = browser.new_page(viewport={"width": 1280, "height": 800})
            # Playwright's 30 s default fails screenshots on a loaded machine; a watchdog
            # only, the test waits on what the page shows.
            page.set_default_timeout(300_000)
            yield page
        finally:
            browser.close()


@pytest.fixture
def served_monster(browser_page, tmp_path):
    """The studio on a copy of monster.json, open in the browser page, playback held so
    that pictures compare; yields (app, page, the camera the page reported)."""
    from animsynth.apps.studio import serve

    load_plugins()
    shutil.copy(MONSTER, tmp_path / "monster.json")
    app = serve(Session(load_graph(tmp_path / "monster.json"), cache_dir=False), port=18765)
    try:
        browser_page.goto(f"http://127.0.0.1:{app.port}/")
        # Pixels are computed from the camera the page reports: wait until it reports the
        # studio's framing, not the default it starts with.
        assert wait_for(lambda: any(np.allclose(c.camera.position, app.server.initial_camera.position,
                                                atol=1e-3) for c in app.server.get_clients().values())), \
            "the page never reported the studio's camera"
        app.playing.value = False
        yield app, browser_page, next(iter(app.server.get_clients().values())).camera
    finally:
        app.stop()


def test_painting_in_the_browser_recomputes_downstream_and_replays(served_monster, tmp_path):
    app, page, camera = served_monster
    app.tool.value, app.radius.value = "erase", 0.8
    model = app.model
    before = model.graph.nodes["wings_scribble"].to_json()
    frames_before = model.animation().frames.copy()
    canvas = page.locator("canvas[data-engine]")
    shot_before = settled_shot(canvas, tmp_path / "before.png")  # the meshes arrived and drew

    x, y = to_pixels(camera, np.array([-0.1, 1.55, 0.85]))  # the left wing's sphere
    page.mouse.click(x, y)
    assert wait_for(lambda: "erased" in app.status.content), "the click did not paint"
    assert model.graph.nodes["wings_scribble"].to_json() != before

    computed = {n for n, s in model.last.statuses.items() if s == "computed"}
    assert "animation" in computed
    assert computed <= nx.descendants(model.graph.dag, "wings_scribble") | {"wings_scribble"}
    assert not np.allclose(model.animation().frames, frames_before)
    np.testing.assert_allclose(app.result_handle.vertices,
                               model.animation().frames[app.frame], atol=1e-5)

    shot_after = settled_shot(canvas, tmp_path / "after.png", unlike=shot_before)
    from io import BytesIO

    from PIL import Image

    pixels = [np.asarray(Image.open(BytesIO(shot)).convert("L"), dtype=float)
              for shot in (shot_before, shot_after)]
    assert pixels[1].std() > 5, "the canvas is blank"
    assert np.abs(pixels[1] - pixels[0]).max() > 50, "the picture did not change"

    # A drag along the front left leg paints the legs layer: one stroke, one run.
    app.layer.value, app.tool.value, app.radius.value = "legs_scribble", "paint", 0.12
    legs_before = model.graph.nodes["legs_scribble"].to_json()
    # Few pointer moves: a software-rendering browser takes most of a second for each.
    path = [to_pixels(camera, np.array([0.42, y, 0.32])) for y in np.linspace(0.25, 0.9, 4)]
    page.mouse.move(*path[0])
    page.mouse.down()
    for point in path[1:]:
        page.mouse.move(*point)
        page.wait_for_timeout(60)  # viser reports drag moves about 20 times a second
    page.mouse.up()
    assert wait_for(lambda: "painted" in app.status.content), "the drag did not paint"
    assert model.graph.nodes["legs_scribble"].to_json() != legs_before
    computed = {n for n, s in model.last.statuses.items() if s == "computed"}
    assert computed <= nx.descendants(model.graph.dag, "legs_scribble") | {"legs_scribble"}

    # The README's pictures: the scribbles with the result, then the partition overlay.
    page.add_style_tag(content=".mantine-Notifications-root { display: none !important; }")
    # They go to docs/ when ANIMSYNTH_WRITE_DOCS=1, so that a plain test run leaves the
    # checkout as it was.
    pictures = DOCS if os.environ.get("ANIMSYNTH_WRITE_DOCS") == "1" else tmp_path
    scribbles = settled_shot(page, pictures / "studio-scribbles.png")
    app.overlay.value = "partitions"
    settled_shot(page, pictures / "studio-partitions.png", unlike=scribbles)
    for name in ("studio-scribbles.png", "studio-partitions.png"):
        grey = np.asarray(Image.open(pictures / name).convert("L"), dtype=float)
        assert grey.std() > 5, f"{name} is blank"


def settled_shot(locator, path: Path | None = None, unlike: bytes | None = None) -> bytes:
    """A screenshot once the page has drawn: not blank, the same twice running, and
    (given ``unlike``) different from an earlier one; waits as long as drawing takes."""
    from io import BytesIO

    from PIL import Image

    def grey(shot: bytes) -> np.ndarray:
        return np.asarray(Image.open(BytesIO(shot)).convert("L"), dtype=float)

    shots = [locator.screenshot()]

    def settled() -> bool:
        shots.append(locator.screenshot())
        last, previous = grey(shots[-1]), grey(shots[-2])
        changed = unlike is None or np.abs(last - grey(unlike)).max() > 50
        return last.std() > 5 and np.array_equal(last, previous) and changed

    assert wait_for(settled), "the page never settled on a drawn picture"
    if path is not None:
        Path(path).write_bytes(shots[-1])
    return shots[-1]


def visible_point_of(mesh, faces: np.ndarray, camera) -> np.ndarray:
    """A centroid of one of ``faces`` that the camera's ray through it hits first (so a
    click there picks that face, not a neighbour in front of it), nearest first."""
    from animsynth.apps.studio.picking import pick_face

    centroids = face_centroids(mesh.vertices, mesh.faces[faces])
    eye = np.asarray(camera.position)
    for index in np.argsort(np.linalg.norm(centroids - eye, axis=1)):
        hit = pick_face(mesh.vertices, mesh.faces, eye, centroids[index] - eye)
        if hit is not None and hit.face == faces[index]:
            return centroids[index]
    raise AssertionError("no face of the part is visible from the camera")


def frontmost(points: np.ndarray, camera) -> int:
    """The index of the point nearest the camera along its view axis: visible on its mesh."""
    from viser.transforms import SO3

    forward = SO3(np.asarray(camera.wxyz)).as_matrix()[:, 2]
    return int(np.argmin(points @ forward))


def test_markers_and_a_pose_edit_by_clicks_in_the_browser(served_monster):
    app, page, camera = served_monster
    model = app.model
    settled_shot(page.locator("canvas[data-engine]"))  # the meshes arrived and drew

    # A marker pair: a vertex of the legs' source (drawn at rest in the row below), then
    # one of the target.
    app.layer.value, app.tool.value = "legs_scribble", "markers"
    page.wait_for_timeout(500)
    source = model.value(model.chain("legs_scribble", "source_mesh").source_mesh)
    on_screen = source.vertices + app.source_offsets()["legs_scribble"]
    pairs_before = len(model.markers("legs_scribble"))
    page.mouse.click(*to_pixels(camera, on_screen[frontmost(on_screen, camera)]))
    assert wait_for(lambda: "source vertex" in app.status.content), app.status.content
    target = model.target_mesh().vertices
    page.mouse.click(*to_pixels(camera, target[frontmost(target, camera)]))
    assert wait_for(lambda: "marker pair added" in app.status.content), app.status.content
    assert len(model.markers("legs_scribble")) == pairs_before + 1
    assert model.graph.nodes["legs_markers"].type == "load_markers"

    # A pose edit: click the front of the front left leg, turn it, commit it.
    app.tool.value = "pose"
    page.wait_for_timeout(500)
    mesh = model.target_mesh()
    parts = model.value("legs_partition").parts
    leg = brush_faces(mesh.vertices, mesh.faces, [0.42, 0.4, 0.2], 0.3)
    part = np.bincount(parts[leg][parts[leg] >= 0]).argmax()
    faces = np.flatnonzero(parts == part)
    page.mouse.click(*to_pixels(camera, visible_point_of(mesh, faces, camera)))
    assert wait_for(lambda: "pose:" in app.status.content), app.status.content
    app.angle.value = 40.0
    assert wait_for(lambda: "40 degrees" in app.status.content), app.status.content
    shown = np.asarray(app.result_handle.vertices)
    assert not np.allclose(shown, model.animation().frames[app.frame], atol=1e-3)
    page.get_by_role("button", name="commit pose").click()
    assert wait_for(lambda: "pose committed" in app.status.content), app.status.content
    rotations = model.graph.nodes[model.result_node].inputs["rotations"]
    assert model.graph.nodes[rotations].type == "pose"
    # The committed result shows, on its frame, what the preview showed.
    np.testing.assert_allclose(model.animation().frames[app.frame], shown, atol=1e-4)


def test_removing_a_layer_keeps_the_pictures_whose_inputs_stay(tmp_path):
    load_plugins()
    shutil.copy(MONSTER, tmp_path / "monster.json")
    model = StudioModel(Session(load_graph(tmp_path / "monster.json"), cache_dir=False))
    model.run()
    # A pose committed on the wings' partition keeps part of the wings' chain alive.
    model.commit_pose("wings_scribble", int(largest_part(model, "wings_scribble")[0]), 20.0)
    before = dict(model.graph.nodes)
    model.remove_layer("wings_scribble")
    removed = set(before) - set(model.graph.nodes)
    assert "wings" in removed and "wings_partition" in model.graph.nodes
    for node in removed:
        spec = before[node]
        if spec.type.startswith(("render_", "save_")):
            assert any(OutputRef.parse(ref).node in removed for ref in spec.inputs.values()), node
    kept_pictures = {n for n in model.graph.nodes if model.graph.nodes[n].type.startswith("render_")}
    assert {"bird_indicator_picture", "warp_picture"} <= kept_pictures


def test_the_studios_geometry_agrees_with_the_nodes_kernels():
    # runtime/ may not import the geometry of nodes/, so the studio has its own small
    # copies of a few rules; they must say what the nodes say.
    from animsynth.nodes.kernels import mesh as node_mesh
    from animsynth.nodes.kernels.layering import layer_times
    from animsynth.nodes.kernels.rotations import matrices_from_quaternions
    from animsynth.nodes.kernels.scribble import faces_in_spheres, faces_near_polyline

    rng = np.random.default_rng(3)
    vertices, faces = grid(6)
    vertices = vertices + 0.2 * rng.normal(size=vertices.shape)
    centroids = node_mesh.face_centroids(vertices, faces)
    np.testing.assert_allclose(face_centroids(vertices, faces), centroids)
    centre, radius = np.array([2.0, 3.0, 0.1]), 1.3
    np.testing.assert_array_equal(brush_faces(vertices, faces, centre, radius),
                                  np.flatnonzero(faces_in_spheres(centroids, centre[None], [radius])))
    start, end = np.array([0.5, 0.5, 0.0]), np.array([5.0, 2.0, 0.3])
    np.testing.assert_array_equal(swept_faces(vertices, faces, start, end, 0.7),
                                  np.flatnonzero(faces_near_polyline(centroids, [start, end], 0.7)))
    quaternion = rng.normal(size=4)
    np.testing.assert_allclose(quaternion_matrix(quaternion), matrices_from_quaternions(
        quaternion / np.linalg.norm(quaternion)), atol=1e-12)
    for n_layer, start_frame, speed, wrap in ((10, 0, 1.0, "clamp"), (7, 3, 0.5, "clamp"),
                                              (5, 2, 1.5, "loop"), (4, 0, 0.3, "loop")):
        _, lower, _, _ = layer_times(30, n_layer, start_frame, speed, wrap)
        shown = [layer_frame(t, n_layer, start_frame, speed, wrap) for t in range(30)]
        np.testing.assert_array_equal(shown, lower)
