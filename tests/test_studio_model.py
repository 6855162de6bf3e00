"""The studio without a browser (issue 7): its pure helpers (overlays, scribble edits,
files), the command, and :class:`StudioModel` editing graphs/monster.json.

Every test that edits gets a model of its own (the ``studio`` fixture, forked from
one template run: see tests/studiotools.py), so no test depends on another's edits.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import networkx as nx
import numpy as np
import pytest
from studiotools import (
    FRONT_LEFT_LEG,
    MONSTER,
    computed,
    grid,
    largest_part,
    part_at,
    ray_onto,
)

from animsynth.apps.studio import (
    History,
    Step,
    StudioModel,
    compact,
    describe_edit,
    face_groups,
    heat_labels,
    heat_top,
    inside_folder,
    label_colour,
    layer_colours,
    layer_labels,
    legend_html,
    painted,
    part_labels,
    relative,
    result_ref,
    scribble_changes,
    scribble_nodes,
)
from animsynth.apps.studio.app import history_text, row_offsets
from animsynth.apps.studio.model import PROPOSALS, mirrored_rays, symmetry_plane
from animsynth.apps.studio.playback import HeldFrames
from animsynth.graph import load_graph
from animsynth.graph.model import OutputRef
from animsynth.nodes.formats import read_animation
from animsynth.nodes.kernels.camera import camera_at
from animsynth.nodes.kernels.layering import layer_times
from animsynth.nodes.kernels.markers import vertex_flexibility
from animsynth.nodes.kernels.mesh import face_centroids
from animsynth.nodes.kernels.picking import rectangle_faces, stroke_faces
from animsynth.nodes.kernels.rotations import matrices_from_quaternions
from animsynth.runtime.cli import build_parser, load_plugins
from animsynth.runtime.session import Session

# -- pure logic ---------------------------------------------------------------------------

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


def test_a_layer_keeps_its_colour_while_others_come_and_go():
    colours = layer_colours(["wings", "legs", "arms"], {})
    assert colours == {"wings": 0, "legs": 1, "arms": 2}
    assert layer_colours(["wings", "arms"], colours) == {"wings": 0, "arms": 2}
    # A new layer takes the free colour; one that comes back takes its own, or, when
    # another holds it by then, a free one.
    assert layer_colours(["wings", "arms", "new"], colours) == {"wings": 0, "arms": 2, "new": 1}
    assert layer_colours(["wings", "new", "legs"], {**colours, "new": 1}) == \
        {"wings": 0, "new": 1, "legs": 2}
    labels = layer_labels(4, [np.array([1, 0, 0, 0], bool), np.array([0, 0, 1, 0], bool)], [0, 2])
    np.testing.assert_array_equal(labels, [0, -1, 2, -1])


def test_the_sources_row_lays_boxes_side_by_side_a_gap_apart_whatever_their_sizes():
    lows = np.array([[0.0, 0.0, 0.0], [-5.0, 2.0, 1.0], [10.0, -1.0, -2.0]])
    highs = lows + [[1.0, 1.0, 1.0], [4.0, 3.0, 2.0], [2.0, 0.5, 4.0]]
    offsets = row_offsets(lows, highs, middle=3.0, top=-1.0, depth=0.5, gap=0.25)
    placed_lows, placed_highs = lows + offsets, highs + offsets
    np.testing.assert_allclose(placed_lows[1:, 0] - placed_highs[:-1, 0], 0.25)
    np.testing.assert_allclose((placed_lows[0, 0] + placed_highs[-1, 0]) / 2, 3.0)
    np.testing.assert_allclose(placed_highs[:, 1], -1.0)
    np.testing.assert_allclose((placed_lows[:, 2] + placed_highs[:, 2]) / 2, 0.5)


class FakeScene:
    """The part of a viser scene that :class:`HeldFrames` uses (add_frame, visible,
    remove), without a server."""

    def __init__(self) -> None:
        self.nodes: dict[str, SimpleNamespace] = {}

    def add_frame(self, name: str, show_axes: bool = True, position=(0.0, 0.0, 0.0)):
        node = SimpleNamespace(visible=True, position=position,
                               remove=lambda: self.remove(name))
        self.nodes[name] = node
        return node

    def remove(self, name: str) -> None:
        """Remove a node and its children, as viser does."""
        for node in [n for n in self.nodes if n == name or n.startswith(name + "/")]:
            del self.nodes[node]


def test_held_frames_are_drawn_once_and_played_by_showing_one_at_a_time():
    frames = np.arange(12.0).reshape(4, 1, 3)
    drawn = []
    scene = FakeScene()
    held = HeldFrames(scene, "/result", lambda node, key: drawn.append(key) or frames[key],
                      (frames,))
    for _ in range(3):  # three loops
        for frame in range(4):
            held.show(frame)
            visible = [key for key, (node, _) in held.nodes.items() if node.visible]
            assert visible == [frame] and held.drawn()[0, 0] == 3 * frame
    assert drawn == [0, 1, 2, 3]  # each frame drawn the first time it was shown, only
    assert held.holds((frames.copy(),)) and not held.holds((frames + 1,))
    held.remove()
    assert scene.nodes == {} and held.nodes == {}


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
    # The studio shows a source at the layer frame the blend node starts from (rounded down).
    _, lower, _, _ = layer_times(frame + 1, 10, start, speed, wrap)
    assert lower[frame] == shown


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
    unmarked = np.flatnonzero(~np.asarray(studio.value("wings_scribble"), dtype=bool))[:5]
    studio.paint_faces("wings_scribble", unmarked)
    path = studio.save("edited.json")
    assert path.parent == Path(studio.graph.base_dir).resolve()
    saved = json.loads(path.read_text())["nodes"]["wings_scribble"]["params"]
    assert saved == studio.graph.nodes["wings_scribble"].params
    assert set(unmarked.tolist()) <= set(saved["faces"])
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
    camera = camera_at(np.array([0.0, 1.0, 6.0]), np.diag([1.0, -1.0, -1.0]), 40.0, 150, 100)
    corners = ([67.5, 45.0], [82.5, 55.0])  # pixels: the middle tenth of the picture each way
    expected = rectangle_faces(mesh.vertices, mesh.faces, camera, *corners)
    assert 0 < len(expected) < len(mesh.faces) / 4
    edit = studio.paint_rectangle("arms_scribble", camera, *corners)
    np.testing.assert_array_equal(edit.faces, expected)
    assert studio.value("arms_scribble")[expected].all()
    studio.paint_rectangle("arms_scribble", camera, *corners, erase=True)
    assert not studio.value("arms_scribble")[expected].any()
    assert studio.paint_rectangle("arms_scribble", camera, [0, 0], [1.5, 1.0]) is None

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
                                  np.where(selection, studio.colours["legs_scribble"], -1))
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
    # The frames the blend node starts each output frame from, over the whole output.
    _, played, _, _ = layer_times(41, source.n_frames, 3, 0.5, studio.param("wings", "wrap"))
    for frame in (0, 3, 8, 40):
        assert studio.source_frame("wings_scribble", frame) == played[frame]
    assert studio.source_frame("wings_scribble", 8) == 2
    studio.set_layer("wings_scribble", start=settings["start"], speed=settings["speed"])
    assert studio.source_frame("wings_scribble", 7) == min(7, source.n_frames - 1)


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


def test_removing_a_layer_gives_the_graph_and_animation_without_it(studio, tmp_path):
    model = studio  # over tmp_path / "monster.json"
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
    view = matrices_from_quaternions(np.array([0.9, 0.1, 0.4, 0.0]))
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
    # Edits of each kind first: a scribble, a marker pair and a committed pose.
    part = largest_part(studio, "legs_scribble")
    studio.paint_faces("legs_scribble", part, erase=True)
    studio.add_marker("wings_scribble", 10, 20)
    studio.commit_pose("legs_scribble", int(part[0]), 20.0)
    path = studio.save("shown.json")
    assert load_graph(path) != load_graph(MONSTER)
    report = tmp_path / "report.json"
    run = subprocess.run([sys.executable, "-m", "animsynth.runtime.cli", "run", str(path),
                          "--no-cache", "-q", "--report", str(report)],
                         capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stderr
    written = read_animation(Path(path).parent / "out" / "monster.npz")
    # The saved file holds float32, as every writer does.
    np.testing.assert_allclose(written.frames, studio.animation().frames, atol=1e-5)


def test_removing_a_layer_keeps_the_pictures_whose_inputs_stay(studio):
    model = studio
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




# -- undo, redo and the history ---------------------------------------------------------------

def test_the_history_undoes_newest_first_and_a_new_edit_forgets_the_undone():
    history = History(limit=3)
    for name in "abcd":
        history.record(Step(name, name, {}, {}))
    assert [step.name for step in history.done] == ["b", "c", "d"]  # the oldest forgotten
    assert history.undo().name == "d" and history.undo().name == "c"
    assert history.names(5) == (["b"], ["c", "d"])
    assert history.redo().name == "c"
    history.record(Step("e", "e", {}, {}))
    assert history.names(2) == (["e", "c"], [])
    assert history.redo() is None
    text = history_text(["paint 3 faces of x"], ["erase 2 faces of x"])
    assert text.index("paint 3 faces") < text.index("undone") < text.index("erase 2 faces")


def test_undo_and_redo_of_every_kind_of_edit_come_back_bit_for_bit_from_the_cache(studio):
    """Each edit's graph and animation, undone one by one back to the start and redone
    to the end: every state comes back exactly, and no node recomputes."""
    def state() -> tuple[dict, np.ndarray]:
        return studio.saved_graph().to_json(), studio.animation().frames

    part = largest_part(studio, "legs_scribble")
    camera = camera_at(np.array([0.0, 1.0, 6.0]), np.diag([1.0, -1.0, -1.0]), 40.0, 150, 100)
    edits = [
        lambda: studio.paint_faces("legs_scribble", part, erase=True),
        lambda: studio.paint_rectangle("arms_scribble", camera, [67.5, 45.0], [82.5, 55.0]),
        lambda: studio.add_marker("wings_scribble", 10, 20),
        lambda: studio.set_layer("wings_scribble", start=3, speed=0.5),
        lambda: studio.commit_pose("legs_scribble", int(part[0]), 20.0),
        lambda: studio.add_layer("legs_source", faces=part.tolist()),
        lambda: studio.remove_layer("arms_scribble"),
    ]
    states = [state()]
    for edit in edits:
        assert edit().result.ok
        states.append(state())
    names = studio.history.names(len(edits))[0]
    assert names[0] == "remove layer arms" and names[-1].startswith("erase")

    for expected in reversed(states[:-1]):
        undone = studio.undo()
        assert computed(undone) == set(), undone.name
        graph, frames = state()
        assert graph == expected[0], undone.name
        np.testing.assert_array_equal(frames, expected[1])
    assert studio.undo() is None
    assert studio.layers == ["wings_scribble", "legs_scribble", "arms_scribble"]

    for expected in states[1:]:
        redone = studio.redo()
        assert computed(redone) == set(), redone.name
        assert state()[0] == expected[0]
        np.testing.assert_array_equal(state()[1], expected[1])
    assert studio.redo() is None
    assert "layer" in studio.graph.nodes and "arms" not in studio.graph.nodes


def test_an_undo_drops_a_pose_preview_and_a_new_edit_ends_the_redo(studio):
    part = largest_part(studio, "legs_scribble")
    before = studio.graph.to_json()
    studio.paint_faces("legs_scribble", part, erase=True)
    studio.preview_pose("legs_scribble", int(part[0]), 15.0)
    studio.undo()
    assert studio.graph.to_json() == before  # no studio_ node left behind
    studio.set_layer("legs_scribble", start=2)
    assert studio.redo() is None
    assert studio.history.names(5) == (["set legs: start 2"], [])


# -- what an edit tells -----------------------------------------------------------------------

def test_a_stroke_that_selects_nothing_or_changes_no_selection_says_so(studio):
    added = studio.add_layer("legs_source")
    layer = studio.layers[-1]
    body = largest_part(studio, layer)  # the body: far more faces than a dab covers
    dab = studio.paint_faces(layer, body[:5])
    assert dab.result.ok and any("selects none" in note for note in dab.notes), dab.notes
    assert not np.asarray(studio.value(studio.chains[layer].selection)).any()
    # On the legs layer, a few faces of the body leave its selection (the legs) as it was.
    legs = studio.paint_faces("legs_scribble", body[:5])
    assert len(legs.notes) == 1 and "did not change" in legs.notes[0], legs.notes
    # A stroke over a whole leg selects it: nothing to warn about.
    leg = part_at(studio, layer, FRONT_LEFT_LEG)
    assert studio.paint_faces(layer, leg).notes == ()
    same = studio.paint_faces(layer, leg)
    assert same.result is None and "nothing ran" in describe_edit(same)
    assert describe_edit(added).startswith(f"**add layer {added.node_id}")


def test_the_run_report_says_when_nothing_recomputed(studio):
    erased = studio.paint_faces("legs_scribble", largest_part(studio, "legs_scribble"), erase=True)
    assert "nothing recomputed" not in describe_edit(erased)
    report = describe_edit(studio.undo())
    assert report.startswith("**undo erase") and "**0 recomputed" in report
    assert "nothing recomputed: every value came from the cache" in report


# -- files ------------------------------------------------------------------------------------

def test_saving_never_replaces_a_file_unless_told(studio, tmp_path):
    opened = tmp_path / "monster.json"
    original = opened.read_bytes()
    studio.paint_faces("legs_scribble", largest_part(studio, "legs_scribble"), erase=True)
    with pytest.raises(ValueError, match="already exists"):
        studio.save("monster.json")  # the graph the studio opened
    assert opened.read_bytes() == original
    first = studio.save("edited.json")
    written = first.read_bytes()
    studio.set_layer("legs_scribble", start=2)
    with pytest.raises(ValueError, match="already exists"):
        studio.save("edited.json")
    assert first.read_bytes() == written
    assert studio.save("edited.json", overwrite=True) == first
    assert load_graph(first) == studio.saved_graph()


# -- graphs without layers --------------------------------------------------------------------

def test_every_graph_of_the_repository_opens_in_the_studio(data_dir):
    load_plugins()
    for path in sorted((MONSTER.parent).glob("*.json")):
        graph = load_graph(path)
        model = StudioModel(Session(graph, cache_dir=False))  # reads the structure; runs nothing
        assert model.layers == scribble_nodes(graph), path.name
        assert OutputRef.parse(model.mesh_ref).node in graph.nodes, path.name


def test_a_plain_transfer_gets_a_first_layer_that_paints_and_undoes(data_dir):
    load_plugins()
    model = StudioModel(Session(load_graph(MONSTER.parent / "horse-camel.json"), cache_dir=False))
    model.run()
    assert model.layers == [] and model.mesh_ref == "target"
    assert model.warped_sources() == model.source_candidates() == ["source"]
    plain = model.animation().frames
    # The horse laid again over the transfer, compounded: the camel moves twice as far
    # where it is painted. The new chain's warp is the graph's own (refined) warp.
    added = model.add_layer("source", mode="compound")
    layer = model.layers[0]
    assert model.graph.nodes["layer_warp"].params == model.graph.nodes["warp"].params
    assert "layer_warp" not in computed(added) and "layer_correspondence" not in computed(added)
    assert model.graph.nodes["transfer"].inputs["gradients"] == "layer"
    unpainted = model.animation().frames
    np.testing.assert_allclose(unpainted, plain, atol=1e-9)  # nothing painted yet

    part = largest_part(model, layer)
    painted_edit = model.paint_faces(layer, part)
    np.testing.assert_array_equal(np.asarray(model.value(model.chains[layer].selection)),
                                  np.isin(np.arange(len(model.target_mesh().faces)), part))
    mesh = model.target_mesh()
    moved = np.linalg.norm(model.animation().frames - plain, axis=2).max(axis=0)
    inside = np.zeros(len(mesh.vertices), dtype=bool)
    inside[mesh.faces[part]] = True
    assert moved[inside].mean() > 10 * moved[~inside].mean()
    assert computed(painted_edit) <= {layer, "layer_selection", "layer_weights", "layer", "transfer"}

    assert computed(model.undo()) == set()
    np.testing.assert_array_equal(model.animation().frames, unpainted)
    model.undo()
    assert model.layers == [] and model.saved_graph() == load_graph(MONSTER.parent / "horse-camel.json")


def test_removing_a_layer_recolours_no_other_and_an_undo_brings_its_colour_back(studio):
    arms = np.asarray(studio.value("arms_scribble"), dtype=bool)
    before = studio.labels("scribbles", "arms_scribble")
    assert studio.colours["arms_scribble"] == 2 and (before[arms] == 2).any()
    studio.remove_layer("legs_scribble")
    after = studio.labels("scribbles", "arms_scribble")
    assert studio.colours["arms_scribble"] == 2
    np.testing.assert_array_equal(after[arms], 2)  # arms is drawn last: it wins overlaps
    studio.undo()
    assert studio.colours["legs_scribble"] == 1
    np.testing.assert_array_equal(studio.labels("scribbles", "arms_scribble"), before)


def test_the_heat_legends_give_the_range_the_colours_span(studio):
    weights = studio.legend("weights", "legs_scribble")
    assert (weights.low, weights.high, weights.open_top) == (0.0, 1.0, False)
    flexibility = studio.value(studio.chains["legs_scribble"].partition).flexibility
    indicator = studio.legend("indicator", "legs_scribble")
    assert indicator.open_top and indicator.high == heat_top(flexibility) > 0
    # The faces at the legend's top and above are red (the last bin), those below not.
    labels = studio.labels("indicator", "legs_scribble")
    assert (labels[flexibility >= indicator.high] == 7).all()
    assert (labels[flexibility < 0.8 * indicator.high] < 7).all()
    assert studio.legend("scribbles", "legs_scribble") is None
    html = legend_html(indicator)
    assert f"{indicator.high:.3g} and above" in html and html.count("rgb(") == 8


def test_a_mirrored_stroke_paints_its_mirror_image_across_the_symmetry_plane(studio):
    mesh = studio.target_mesh()
    # The monster is its own mirror image across z = 0, its left and right sides.
    axis, position = studio.mirror_plane()
    assert axis == 2 and abs(position) < 1e-3
    assert symmetry_plane(mesh.vertices * [1.0, 1.0, 3.0]) == (2, pytest.approx(position * 3))
    leg = part_at(studio, "legs_scribble", FRONT_LEFT_LEG)
    ray = ray_onto(studio, int(leg[len(leg) // 2]))
    radius = 0.05
    studio.paint_faces("legs_scribble", np.flatnonzero(studio.value("legs_scribble")), erase=True)
    studio.paint_stroke("legs_scribble", [ray], radius, mirror=True)
    painted_faces = np.flatnonzero(studio.value("legs_scribble"))
    one_side = stroke_faces(mesh.vertices, mesh.faces, [ray], radius)
    np.testing.assert_array_equal(painted_faces, np.union1d(one_side, stroke_faces(
        mesh.vertices, mesh.faces, mirrored_rays([ray], (axis, position)), radius)))
    centroids = face_centroids(mesh.vertices, mesh.faces)
    assert (centroids[one_side, 2] > 0).all() and (centroids[painted_faces, 2] < 0).sum() >= \
        0.5 * len(one_side)


def test_the_brush_radius_is_bounded_by_the_targets_size(studio):
    ray = ray_onto(studio, 0)
    diagonal = np.linalg.norm(np.ptp(studio.target_mesh().vertices, axis=0))
    with pytest.raises(ValueError, match="at most"):
        studio.paint_stroke("legs_scribble", [ray], 0.31 * diagonal)
    assert studio.paint_stroke("legs_scribble", [ray], 0.3 * diagonal) is not None


def test_marker_proposals_lie_where_the_source_bends_and_accepting_one_adds_that_pair(studio):
    layer = "legs_scribble"
    chain = studio.chains[layer]
    source = studio.value(chain.source_mesh)
    pairs = studio.markers(layer)
    proposals = studio.proposed_markers(layer)
    assert proposals.shape == (PROPOSALS, 2) and proposals.dtype == np.int64
    assert studio.proposed_markers(layer) is proposals  # kept while nothing changes
    # New source vertices, each on faces flexible beyond most of the source's.
    assert not np.isin(proposals[:, 0], pairs[:, 0]).any()
    weights = vertex_flexibility(source.vertices, source.faces, studio.value(chain.indicator))
    assert (weights[proposals[:, 0]] > np.percentile(weights, 90)).all()
    # Each target vertex is where the warp puts its source vertex: within a few percent
    # of the target's diagonal of the warped source vertex.
    warped = studio.value(f"{chain.warp}.source").vertices[proposals[:, 0]]
    target = studio.target_mesh().vertices
    assert np.linalg.norm(target[proposals[:, 1]] - warped, axis=1).max() \
        < 0.05 * np.linalg.norm(np.ptp(target, axis=0))

    edit = studio.accept_proposal(layer, 2)
    np.testing.assert_array_equal(studio.markers(layer), [*pairs.tolist(), proposals[2].tolist()])
    assert edit.node_id == "legs_markers" and "legs_warp" in computed(edit)
    after = studio.proposed_markers(layer)
    assert after is not proposals and proposals[2, 0] not in after[:, 0]
    studio.undo()
    np.testing.assert_array_equal(studio.markers(layer), pairs)
    np.testing.assert_array_equal(studio.proposed_markers(layer), proposals)

    for bad in (PROPOSALS, -1, 1.5, "0"):
        with pytest.raises(ValueError, match="proposal"):
            studio.accept_proposal(layer, bad)
    with pytest.raises(ValueError, match="proposal count"):
        studio.proposed_markers(layer, count=-2)
    with pytest.raises(ValueError, match="no layer"):
        studio.proposed_markers("no_such_layer")
    np.testing.assert_array_equal(studio.markers(layer), pairs)
