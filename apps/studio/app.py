"""The viser front end of a :class:`~animsynth.apps.studio.model.StudioModel`.

The scene holds the target (left, coloured by the chosen overlay), the
result (right) and each layer's source animation in a row below them. The
pointer does what the "tool" says, with viser's scene events:

- paint / erase: drag on the target (a stroke: one dab per pointer move,
  applied when the button is released), click for one dab, or shift-drag a
  rectangle (faces seen from the camera whose centroids fall inside);
- markers: click a vertex of the chosen layer's source (shown at rest),
  then one of the target: the pair joins the layer's markers;
- pose: click a face of a stiff part; the angle slider, or a drag on the
  target around the part, turns it about the view axis and the frame on
  screen is re-solved; "commit pose" keeps it.

Every callback is guarded: a rejected input is reported in the status line
and the server keeps serving.
"""

from __future__ import annotations

import threading
import traceback
from collections.abc import Callable
from typing import Any

import numpy as np

from animsynth.apps.studio.layers import LAYER_TYPES
from animsynth.apps.studio.model import StudioModel, describe_run
from animsynth.apps.studio.overlays import (
    OVERLAYS,
    compact,
    face_groups,
    heat_labels,
    label_colour,
    relative,
)
from animsynth.graph.errors import GraphError
from animsynth.nodes.kernels.camera import Camera, camera_at, camera_basis, project, ray_directions
from animsynth.nodes.kernels.mesh import face_centroids
from animsynth.nodes.kernels.picking import nearest_corner, pick_face, screen_turn
from animsynth.nodes.kernels.rotations import matrices_from_quaternions
from animsynth.runtime.session import Session

TOOLS = ("paint", "erase", "markers", "pose")
NEW_CREATURE = "(new creature)"
RESULT_COLOUR = (230, 200, 150)
MARKER_COLOUR = (230, 30, 30)
# No shadows: they add little to meshes side by side and double what a software
# renderer (a headless browser, a machine without a GPU) draws each frame.
PLAIN = {"cast_shadow": False, "receive_shadow": False}


def view_of(camera: Any) -> Camera:
    """The :class:`~animsynth.nodes.kernels.camera.Camera` of a viser client's camera.

    viser reports the eye, a quaternion (w-x-y-z) that turns OpenCV's camera
    frame (x right, y down, z forward) into the world, the vertical field of
    view in radians and the canvas's size in pixels.

    Raises
    ------
    ValueError
        a field of view or canvas size that no canvas has (the browser reports them).
    """
    fov, width, height = float(camera.fov), int(camera.image_width), int(camera.image_height)
    if not (0 < fov < np.pi and width > 0 and height > 0 and 1e-3 < width / height < 1e3):
        raise ValueError(f"the browser reported a camera with fov {fov} on a {width} x {height} "
                         "canvas")
    return camera_at(np.asarray(camera.position, dtype=np.float64),
                     matrices_from_quaternions(np.asarray(camera.wxyz, dtype=np.float64)),
                     np.degrees(fov), width, height)


def pixels_of(camera: Camera, screen: Any) -> np.ndarray:
    """(2,) pixels of the camera's picture at a screen position as viser's pointer events
    give it: [0, 1] across the canvas from its upper-left corner."""
    return np.asarray(screen, dtype=np.float64) * [camera.width, camera.height]


def pointer_ray(camera: Camera, screen: Any) -> tuple[np.ndarray, np.ndarray]:
    """The ray (origin, unit direction) from the eye through a screen position in [0, 1]^2."""
    return camera.eye.copy(), ray_directions(camera, pixels_of(camera, screen))


class ColouredMesh:
    """A mesh drawn as one viser sub-mesh per face label, each with only its own vertices,
    so that moving it (a new frame) sends each vertex about once."""

    def __init__(self, server: Any, name: str, faces: np.ndarray, labels: np.ndarray,
                 colours: Callable[[int], tuple[int, int, int]], vertices: np.ndarray,
                 position: np.ndarray) -> None:
        self.groups = []
        for label, ids in face_groups(labels).items():
            used, local = compact(faces[ids])
            handle = server.scene.add_mesh_simple(
                f"{name}/{label + 1}", vertices[used], local, color=colours(label),
                side="double", position=tuple(position), **PLAIN)
            self.groups.append((used, handle))

    def move(self, vertices: np.ndarray) -> None:
        """Show new vertex positions (n, 3)."""
        for used, handle in self.groups:
            handle.vertices = vertices[used].astype(np.float32)

    def remove(self) -> None:
        """Take the mesh's sub-meshes out of the scene."""
        for _, handle in self.groups:
            handle.remove()


class StudioApp:
    """The viser front end of a :class:`StudioModel`: scene, controls and playback.

    Parameters
    ----------
    model : the studio's state
    host, port : where the server listens (viser moves to the next free port
        when ``port`` is taken; :attr:`port` is the one it got)
    graph_name : the file name offered when saving
    """

    def __init__(self, model: StudioModel, host: str = "127.0.0.1", port: int = 8080,
                 graph_name: str = "graph.json") -> None:
        import viser  # the web front end only; the engine runs without it

        self.model = model
        self.server = viser.ViserServer(host=host, port=port, verbose=False)
        self.port = self.server.get_port()
        self.target: ColouredMesh | None = None
        self.result_handle: Any = None
        self.sources: dict[str, ColouredMesh] = {}
        self.frame = 0
        self.stroke: list[tuple[np.ndarray, np.ndarray]] = []
        # Where a pose drag began: the part's centre on screen and the angle then.
        self.turn_start: tuple[np.ndarray, float] | None = None
        # The source vertex of a marker pair being placed, with the layer it belongs to.
        self.pending_source_vertex: tuple[str, int] | None = None
        # (layer, source vertex per marker, point cloud) of the markers shown on a source.
        self.source_markers: tuple[str, np.ndarray, Any] | None = None
        self.pose_face: int | None = None
        self.stopped = threading.Event()
        mesh = model.target_mesh()
        self.diagonal = float(np.linalg.norm(np.ptp(mesh.vertices, axis=0))) or 1.0
        self.result_offset = np.array([1.2 * float(np.ptp(mesh.vertices[:, 0]))
                                       + 0.1 * self.diagonal, 0.0, 0.0])
        self._build_gui(graph_name)
        self._frame_camera(mesh.vertices)
        self.server.scene.on_click()(self._guarded(self._on_click))
        self.server.scene.on_rect_select(modifier="shift")(self._guarded(self._on_rectangle))
        self.refresh()
        self.player = threading.Thread(target=self._play, name="studio-player", daemon=True)
        self.player.start()

    # -- controls ---------------------------------------------------------------------
    def _build_gui(self, graph_name: str) -> None:
        gui, model = self.server.gui, self.model
        gui.add_markdown("**animsynth studio**: drag on the left mesh to paint the chosen "
                         "layer (shift-drag: a rectangle)")
        self.layer = gui.add_dropdown("layer", model.layers, initial_value=model.layers[0])
        self.tool = gui.add_dropdown("tool", TOOLS, initial_value="paint")
        step = round(0.005 * self.diagonal, 4)
        self.radius = gui.add_slider("brush radius", min=step, max=round(0.3 * self.diagonal, 4),
                                     step=step, initial_value=round(0.05 * self.diagonal, 4))
        self.overlay = gui.add_dropdown("overlay", OVERLAYS, initial_value=OVERLAYS[0])
        self.source_heat = gui.add_checkbox("sources by indicator", True)
        frames = model.animation().frames
        self.frame_slider = gui.add_slider("frame", min=0, max=max(len(frames) - 1, 1), step=1,
                                           initial_value=0)
        self.playing = gui.add_checkbox("play", True)
        with gui.add_folder("layer settings"):
            self.mode = gui.add_dropdown("mode", LAYER_TYPES, initial_value=LAYER_TYPES[0])
            self.start = gui.add_number("start frame", 0, min=0, step=1)
            self.speed = gui.add_number("speed", 1.0, min=0.001, step=0.1)
            apply_layer = gui.add_button("apply mode and timing")
            remove_layer = gui.add_button("remove layer")
        with gui.add_folder("add a layer"):
            self.new_source = gui.add_dropdown("source", [*model.source_candidates(), NEW_CREATURE],
                                               initial_value=NEW_CREATURE)
            self.new_kind = gui.add_text("creature kind", "bird")
            self.new_motion = gui.add_text("creature motion", "default")
            self.new_mode = gui.add_dropdown("new mode", LAYER_TYPES, initial_value=LAYER_TYPES[0])
            add_layer = gui.add_button("add layer")
        with gui.add_folder("markers"):
            self.marker_list = gui.add_markdown("")
            self.marker_index = gui.add_number("pair to remove", 0, min=0, step=1)
            remove_marker = gui.add_button("remove pair")
        with gui.add_folder("pose"):
            self.angle = gui.add_slider("angle", min=-180.0, max=180.0, step=1.0, initial_value=0.0)
            commit_pose = gui.add_button("commit pose")
            discard_pose = gui.add_button("discard pose")
        with gui.add_folder("files"):
            self.save_name = gui.add_text("save as", graph_name)
            save = gui.add_button("save graph")
            self.export_name = gui.add_text("export as", "out/studio.glb")
            export = gui.add_button("export animation")
        self.status = gui.add_markdown("")
        self.run_report = gui.add_markdown("")

        for control in (self.layer, self.overlay, self.source_heat, self.tool):
            control.on_update(self._guarded(lambda _: self.refresh()))
        self.frame_slider.on_update(self._guarded(lambda _: self.show_frame(int(self.frame_slider.value))))
        self.angle.on_update(self._guarded(lambda _: self._preview_pose()))
        for button, action in ((apply_layer, self._apply_layer), (remove_layer, self._remove_layer),
                               (add_layer, self._add_layer), (remove_marker, self._remove_marker),
                               (commit_pose, self._commit_pose), (discard_pose, self._discard_pose),
                               (save, self._save), (export, self._export)):
            button.on_click(self._guarded(lambda _, act=action: act()))

    def _frame_camera(self, vertices: np.ndarray) -> None:
        # The creatures and most scanned meshes are y-up; look at the target and result pair
        # from the front and a little above, the sources' row in view below them.
        self.server.scene.set_up_direction("+y")
        low = vertices.min(axis=0) - [0.0, self.source_drop(), 0.0]
        high = vertices.max(axis=0) + self.result_offset
        # Aim right of the middle, so that the meshes sit left of the control panel.
        centre = (low + high) / 2 + [0.12 * (high[0] - low[0]), 0.0, 0.0]
        camera = self.server.initial_camera
        camera.look_at = tuple(centre)
        camera.position = tuple(centre + np.array([0.0, 0.2, 1.0])
                                * 0.65 * float(np.linalg.norm(high - low)))

    def _guarded(self, callback: Callable[[Any], None]) -> Callable[[Any], None]:
        """The callback, with any error shown in the status line instead of ending the server."""
        def guarded(event: Any) -> None:
            try:
                callback(event)
            except (ValueError, TypeError, KeyError, GraphError) as error:
                self.status.content = f"rejected: {error}"
            except Exception:  # a bug: keep serving, but say so and keep the traceback
                traceback.print_exc()
                self.status.content = "internal error (traceback on the server's console)"
        return guarded

    def _report(self, result: Any, seconds: float) -> None:
        if result is not None:
            self.run_report.content = describe_run(result, seconds)

    # -- drawing ----------------------------------------------------------------------
    def refresh(self) -> None:
        """Redraw everything that depends on node values: target, sources, markers, result."""
        with self.model.lock:
            layers = self.model.layers
            if self.layer.options != tuple(layers):
                self.layer.options = layers
            layer = str(self.layer.value)
            settings = self.model.layer_settings(layer) if self.model.chains[layer].layer_node \
                else None
            if settings:
                self.mode.value, self.start.value, self.speed.value = (
                    settings["mode"], settings["start"], settings["speed"])
            self.show_target()
            self.show_sources()
            self.show_markers()
            self.show_frame(self.frame)
            self._report(self.model.last, self.model.last_seconds)

    def show_target(self) -> None:
        """Draw the target mesh coloured by the chosen overlay, or, while a pose is being
        edited, with the part that turns in the layer's colour."""
        mesh = self.model.target_mesh()
        overlay, layer = str(self.overlay.value), str(self.layer.value)
        labels = self.model.labels(overlay, layer)
        if self.tool.value == "pose" and self.pose_face is not None:
            overlay, labels = "selection", np.full(len(mesh.faces), -1)
            labels[self.model.pose_faces] = self.model.layers.index(layer)
        if self.target is not None:
            self.target.remove()
        self.target = ColouredMesh(self.server, "/target", mesh.faces, labels,
                                   lambda label: label_colour(overlay, label), mesh.vertices,
                                   np.zeros(3))
        for _, handle in self.target.groups:
            handle.on_drag("left")(self._on_drag)

    def source_drop(self) -> float:
        """How far below the target the row of sources is drawn."""
        return 1.2 * float(np.ptp(self.model.target_mesh().vertices[:, 1])) + 0.1 * self.diagonal

    def source_offsets(self) -> dict[str, np.ndarray]:
        """Where each layer's source is drawn: centred in equal slots of a row under the
        target and the result."""
        target = self.model.target_mesh().vertices
        layers = [layer for layer in self.model.layers if self.model.chains[layer].source]
        left, right = target[:, 0].min(), target[:, 0].max() + self.result_offset[0]
        slot = (right - left) / max(len(layers), 1)
        centre_y = target[:, 1].mean() - self.source_drop()
        offsets = {}
        for index, layer in enumerate(layers):
            rest = self.model.source_animation(layer).reference.vertices
            middle = (rest.min(axis=0) + rest.max(axis=0)) / 2
            offsets[layer] = np.array([left + (index + 0.5) * slot, centre_y,
                                       target[:, 2].mean()]) - middle
        return offsets

    def show_sources(self) -> None:
        """Draw each layer's source, by its indicator when asked (blue stiff, red flexible)."""
        for source in self.sources.values():
            source.remove()
        self.sources = {}
        for layer, offset in self.source_offsets().items():
            index = self.model.layers.index(layer)
            animation = self.model.source_animation(layer)
            faces = animation.reference.faces
            indicator = self.model.source_indicator(layer)
            by_indicator = bool(self.source_heat.value) and indicator is not None
            # Plain, a source is drawn in its layer's colour (label = layer index).
            overlay = "indicator" if by_indicator else "scribbles"
            labels = heat_labels(relative(indicator)) if by_indicator \
                else np.full(len(faces), index)
            self.sources[layer] = ColouredMesh(
                self.server, f"/sources/{layer}", faces, labels,
                lambda label, overlay=overlay: label_colour(overlay, label),
                animation.reference.vertices, offset)

    def show_markers(self) -> None:
        """Show the chosen layer's marker pairs on its source (at rest) and on the target."""
        layer = str(self.layer.value)
        chain = self.model.chains[layer]
        if chain.markers is None or chain.source_mesh is None:
            self.marker_list.content = "this layer has no markers node"
            self.source_markers = None
            for cloud in ("/markers/target", "/markers/source"):  # the last layer's
                self.server.scene.remove_by_name(cloud)
            return
        pairs = self.model.markers(layer)
        source_mesh = self.model.value(chain.source_mesh)
        size = 0.015 * self.diagonal
        self.server.scene.add_point_cloud(
            "/markers/target", self.model.target_mesh().vertices[pairs[:, 1]], MARKER_COLOUR,
            point_size=size, point_shape="circle")
        # Kept, so that the source's markers move with its frames (see show_frame).
        self.source_markers = (layer, pairs[:, 0], self.server.scene.add_point_cloud(
            "/markers/source", source_mesh.vertices[pairs[:, 0]], MARKER_COLOUR,
            point_size=size, point_shape="circle", precision="float32",
            position=tuple(self.source_offsets().get(layer, np.zeros(3)))))
        listed = ", ".join(f"{i}: {s}->{t}" for i, (s, t) in enumerate(pairs.tolist()))
        self.marker_list.content = f"{len(pairs)} pairs (source->target vertex): {listed}"

    def show_frame(self, frame: int) -> None:
        """Show one frame of the result, and the frame each source plays then."""
        with self.model.lock:  # a scrub arrives on its own thread; edits rebuild the sources
            self._show_frame(frame)

    def _show_frame(self, frame: int) -> None:
        animation = self.model.animation()
        self.frame = frame % len(animation.frames)
        vertices = animation.frames[self.frame].astype(np.float32)
        if self.result_handle is None:
            self.result_handle = self.server.scene.add_mesh_simple(
                "/result", vertices, animation.reference.faces, color=RESULT_COLOUR,
                side="double", position=tuple(self.result_offset), **PLAIN)
        else:
            # Only the positions change from frame to frame: send those alone.
            self.result_handle.vertices = vertices
        at_rest = self.tool.value == "markers"  # markers are placed on the rest pose
        for layer, source in self.sources.items():
            animation = self.model.source_animation(layer)
            shown = animation.reference.vertices if at_rest \
                else animation.frames[self.model.source_frame(layer, self.frame)]
            source.move(shown)
            if self.source_markers is not None and self.source_markers[0] == layer:
                self.source_markers[2].points = shown[self.source_markers[1]].astype(np.float32)

    # -- pointer ----------------------------------------------------------------------
    def _on_click(self, event: Any) -> None:
        tool = str(self.tool.value)
        if tool in ("paint", "erase"):
            self._finish_stroke([(np.asarray(event.ray_origin), np.asarray(event.ray_direction))])
        elif tool == "markers":
            self._place_marker(np.asarray(event.ray_origin), np.asarray(event.ray_direction))
        else:
            mesh = self.model.target_mesh()
            hit = pick_face(mesh.vertices, mesh.faces, event.ray_origin, event.ray_direction)
            if hit is None:
                self.status.content = "the click missed the target"
                return
            self.pose_face = hit.face
            self._preview_pose()
            self.show_target()  # the part that turns

    async def _on_drag(self, event: Any) -> None:
        # Async, so that viser delivers the phases in order; what takes time (the paint,
        # the pose preview) runs in a thread, so that the event loop keeps serving.
        self._guarded(self._drag_phase)(event)

    def _in_background(self, callback: Callable[[Any], None], argument: Any) -> None:
        threading.Thread(target=self._guarded(callback), args=(argument,), daemon=True).start()

    def _drag_phase(self, event: Any) -> None:
        if self.tool.value == "pose":
            self._turn(event)
            return
        if self.tool.value not in ("paint", "erase"):
            return
        if event.phase == "start":
            self.stroke = []
        self.stroke.append(pointer_ray(view_of(event.client.camera), event.end_screen_pos))
        if event.phase == "end":
            rays, self.stroke = self.stroke, []
            self._in_background(self._finish_stroke, rays)

    def _turn(self, event: Any) -> None:
        """In the pose tool, a drag on the target turns the part by the angle the pointer
        sweeps about the part's centre on screen (through the angle slider, which previews)."""
        if self.pose_face is None or not len(self.model.pose_faces):
            return
        camera = view_of(event.client.camera)
        if event.phase == "start":
            mesh = self.model.target_mesh()
            centre = face_centroids(mesh.vertices, mesh.faces[self.model.pose_faces]).mean(axis=0)
            self.turn_start = (project(camera, centre[None])[0][0], float(self.angle.value))
        elif self.turn_start is not None:
            centre, angle = self.turn_start
            swept = screen_turn(centre, pixels_of(camera, event.start_screen_pos),
                                pixels_of(camera, event.end_screen_pos))
            # Setting the slider previews the pose at once (viser calls its callback).
            self._in_background(lambda turned: setattr(self.angle, "value", turned),
                                float(np.clip(angle + swept, -180.0, 180.0)))

    def _finish_stroke(self, rays: list[tuple[np.ndarray, np.ndarray]]) -> None:
        erase = self.tool.value == "erase"
        edit = self.model.paint_stroke(str(self.layer.value), rays, float(self.radius.value),
                                       erase=erase)
        self._painted(edit, erase, "the stroke missed the target", "")

    def _on_rectangle(self, event: Any) -> None:
        if self.tool.value not in ("paint", "erase"):
            self.status.content = "a rectangle paints or erases; choose that tool"
            return
        erase = self.tool.value == "erase"
        camera = view_of(event.client.camera)
        edit = self.model.paint_rectangle(str(self.layer.value), camera,
                                          pixels_of(camera, event.screen_min),
                                          pixels_of(camera, event.screen_max), erase=erase)
        self._painted(edit, erase, "the rectangle took no faces", " (rectangle)")

    def _painted(self, edit: Any, erase: bool, missed: str, how: str) -> None:
        if edit is None:
            self.status.content = missed
            return
        self._after_edit(edit, f"{'erased' if erase else 'painted'} {len(edit.faces)} faces of "
                               f"`{edit.node_id}`{how}")

    def _place_marker(self, origin: np.ndarray, direction: np.ndarray) -> None:
        """A click on the source's rest pose holds a vertex; one on the target adds the pair."""
        layer = str(self.layer.value)
        chain = self.model.chain(layer, "markers", "source_mesh")
        source_mesh = self.model.value(chain.source_mesh)
        target_mesh = self.model.target_mesh()
        offset = self.source_offsets().get(layer, np.zeros(3))
        on_source = pick_face(source_mesh.vertices + offset, source_mesh.faces, origin, direction)
        on_target = pick_face(target_mesh.vertices, target_mesh.faces, origin, direction)
        if on_source and (on_target is None or on_source.distance < on_target.distance):
            vertex = nearest_corner(source_mesh.vertices + offset, source_mesh.faces, on_source)
            self.pending_source_vertex = (layer, vertex)
            self.status.content = f"source vertex {vertex}: now click the target vertex it matches"
        elif on_target and self.pending_source_vertex and self.pending_source_vertex[0] == layer:
            target_vertex = nearest_corner(target_mesh.vertices, target_mesh.faces, on_target)
            edit = self.model.add_marker(layer, self.pending_source_vertex[1], target_vertex)
            self.pending_source_vertex = None
            self.refresh()
            self.status.content = f"marker pair added to `{edit.node_id}`"
        else:
            self.status.content = "click a vertex of the layer's source first (bottom row)"

    # -- buttons ------------------------------------------------------------------------
    def _after_edit(self, edit: Any, message: str) -> None:
        self.refresh()
        # The status is set last, so that a reader who sees it sees the redrawn scene too.
        self._report(edit.result, edit.seconds)
        self.status.content = message

    def _apply_layer(self) -> None:
        edit = self.model.set_layer(str(self.layer.value), mode=str(self.mode.value),
                                    start=int(self.start.value), speed=float(self.speed.value))
        self._after_edit(edit, f"`{edit.node_id}`: {edit.changes or 'unchanged'}")

    def _remove_layer(self) -> None:
        edit = self.model.remove_layer(str(self.layer.value))
        self.layer.value = self.model.layers[0]
        self._after_edit(edit, f"removed layer `{edit.node_id}` ({len(edit.changes['removed'])} "
                               "nodes)")

    def _add_layer(self) -> None:
        choice = str(self.new_source.value)
        source: str | dict[str, Any] = choice if choice != NEW_CREATURE else {
            "kind": str(self.new_kind.value), "motion": str(self.new_motion.value)}
        edit = self.model.add_layer(source, mode=str(self.new_mode.value))
        self.new_source.options = [*self.model.source_candidates(), NEW_CREATURE]
        self.layer.options = self.model.layers
        self.layer.value = self.model.layers[-1]
        self._after_edit(edit, f"added layer `{edit.node_id}`: paint where it applies")

    def _remove_marker(self) -> None:
        edit = self.model.remove_marker(str(self.layer.value), self.marker_index.value)
        self._after_edit(edit, f"marker pair removed from `{edit.node_id}`")

    def _pose_arguments(self) -> tuple[Any, ...]:
        if self.pose_face is None:
            raise ValueError("choose the pose tool and click a stiff part of the target first")
        clients = list(self.server.get_clients().values())
        # View-to-world, columns right, up and towards the viewer: the pose node's view.
        camera = view_of(clients[0].camera) if clients else None
        view = camera_basis(camera.eye, camera.center, camera.up).T if camera else None
        return str(self.layer.value), self.pose_face, float(self.angle.value), view, self.frame

    def _preview_pose(self) -> None:
        if self.tool.value != "pose" or self.pose_face is None:
            return
        self.playing.value = False
        vertices = self.model.preview_pose(*self._pose_arguments())
        self.result_handle.vertices = vertices.astype(np.float32)
        self._report(*self.model.last_preview)
        self.status.content = (f"pose: {len(self.model.pose_faces)} faces turned "
                               f"{self.angle.value:.0f} degrees (not committed)")

    def _commit_pose(self) -> None:
        edit = self.model.commit_pose(*self._pose_arguments())
        self.pose_face = None
        self._after_edit(edit, f"pose committed as `{edit.node_id}`")

    def _discard_pose(self) -> None:
        self.model.discard_pose()
        self.pose_face = None
        self.refresh()
        self.status.content = "pose preview discarded"

    def _save(self) -> None:
        path = self.model.save(str(self.save_name.value))
        self.status.content = f"saved {path.name}"

    def _export(self) -> None:
        edit = self.model.export(str(self.export_name.value))
        self._report(edit.result, edit.seconds)
        self.status.content = f"exported {edit.node_id}"

    # -- playback -----------------------------------------------------------------------
    def _play(self) -> None:
        """Advance the frame while "play" is ticked, at the animation's frame rate."""
        while not self.stopped.is_set():
            fps = 24.0
            try:
                with self.model.lock:
                    animation = self.model.animation()
                    fps = float(getattr(animation, "fps", fps)) or fps
                    if self.playing.value:
                        # Assigning the slider calls its update callback, which shows the frame.
                        self.frame_slider.value = (self.frame + 1) % len(animation.frames)
            except Exception:  # the player must outlive a failed run; the status tells
                traceback.print_exc()
            self.stopped.wait(1.0 / fps)

    def stop(self) -> None:
        """Stop playback and the server."""
        self.stopped.set()
        self.player.join(timeout=2)
        self.server.stop()


def serve(session: Session, host: str = "127.0.0.1", port: int = 8080,
          graph_name: str = "graph.json") -> StudioApp:
    """Run the session once and start the studio on it; the caller keeps it alive."""
    model = StudioModel(session)
    model.run()
    return StudioApp(model, host, port, graph_name)
