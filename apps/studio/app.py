"""The viser front end of a :class:`~animsynth.apps.studio.model.StudioModel`.

The scene holds the target (in the middle, where the camera orbits, coloured
by the chosen overlay), the result (left) and each layer's source animation
in a row below them, each labelled; the result and the sources play from
frames held in the browser (:mod:`.playback`). The pointer does what the
"tool" says, with viser's scene events:

- paint / erase: drag on the target (a stroke: one dab per pointer move,
  drawn as it goes with the brush's ring and applied when the button is
  released, mirrored across the target's symmetry plane when asked), click
  for one dab, or shift-drag a rectangle (faces seen from the camera whose
  centroids fall inside);
- markers: click a vertex of the chosen layer's source (shown at rest),
  then one of the target: the pair joins the layer's markers; "propose
  markers" shows the pairs the studio proposes (where the source bends and
  no marker is near, the model's ``proposed_markers``) as magenta diamonds
  numbered P0 (the most important) on, and "accept proposal" adds one;
- pose: click a face of a stiff part; the angle slider, or a drag on the
  target around the part, turns it about the view axis and the frame on
  screen is re-solved; "commit pose" keeps it.

Each browser tab is a :class:`Tab`: its own layer, tool, brush radius,
overlay (and the target drawn with it), status line and stroke being
dragged, in viser's client-scoped GUI and scene. What every tab shares is
the graph: the result and sources, playback, the history with undo and
redo, the busy line and the last edit's run report. Edits from several tabs
run one after the other on the model's lock, each seeing the last one's
graph, and every tab is redrawn after each.

While an edit runs, the buttons are disabled and a click on one is
refused (a double click adds one layer, not two); pointer edits (strokes,
rectangles, marker pairs) wait their turn instead, so that no tab loses
the dabs it painted. Every callback is guarded: a rejected input is
reported in the tab's status line and the server keeps serving.
"""

from __future__ import annotations

import contextlib
import functools
import threading
import time
import traceback
from collections.abc import Awaitable, Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from animsynth.apps.studio.layers import LAYER_TYPES, node_of
from animsynth.apps.studio.model import (
    MAX_BRUSH,
    Edit,
    StudioModel,
    brushed_faces,
    describe_edit,
    describe_run,
)
from animsynth.apps.studio.overlays import (
    BASE_COLOUR,
    OVERLAYS,
    Legend,
    compact,
    face_groups,
    heat_labels,
    label_colour,
    legend_html,
    relative,
)
from animsynth.apps.studio.playback import HeldFrames
from animsynth.graph.errors import GraphError
from animsynth.nodes.kernels.camera import Camera, camera_at, camera_basis, project, ray_directions
from animsynth.nodes.kernels.mesh import face_centroids, vertex_normals
from animsynth.nodes.kernels.picking import Hit, nearest_corner, pick_face, screen_turn
from animsynth.nodes.kernels.rotations import matrices_from_quaternions
from animsynth.runtime.session import Session

TOOLS = ("paint", "erase", "markers", "pose")
NEW_CREATURE = "(new creature)"
# What a tab's layer list holds while the graph has no layer (a plain transfer).
NO_LAYER = "(no layer yet)"
# How many edits the history list names.
HISTORY_SHOWN = 8
# A click on a button this soon after the edit of the tab's last click on it ended is
# that click's double: one click. Counted from the edit's end, not from the first click,
# since a busy machine may deliver the second click only once the edit lets it.
DOUBLE_CLICK_SECONDS = 0.5
RESULT_COLOUR = (230, 200, 150)
MARKER_COLOUR = (230, 30, 30)
# Marker dots, of the target's diagonal: small, so that the paint shows around them.
MARKER_SIZE = 0.008
# How far from the target, in the middle of the canvas, the camera frames the layout on
# each side: fractions of the canvas's half-width and half-height (the control panel
# covers the right side), on a canvas this wide for its height.
FRAMED = {"left": 0.92, "right": 0.4, "above": 0.8, "below": 0.85}
CANVAS_ASPECT = 1.6
# The brush's ring: segments of its circle, its colour, and how far off the surface the
# ring and the dabs of a stroke are drawn (of the target's diagonal), in front of its paint.
RING_SEGMENTS = 48
RING_COLOUR = (255, 255, 255)
LIFT = 0.002
# The chosen source vertex of a marker pair being placed.
PICKED_COLOUR = (255, 215, 0)
# Proposed marker pairs: diamonds this many times a marker dot's size, in a colour that
# neither the markers, the indicator's blue to red nor the scribbles' palette use.
PROPOSAL_COLOUR = (255, 0, 255)
PROPOSAL_SIZE = 2.5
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


def history_text(done: Sequence[str], undone: Sequence[str]) -> str:
    """Markdown listing the last edits, newest first (the one undo takes back first),
    and those undone that redo brings back, next first."""
    lines = ["**history**, newest first"]
    lines += [f"{index}. {name}" for index, name in enumerate(done, 1)] or ["- no edit yet"]
    if undone:
        lines += ["", "**undone**, redo brings back the first"]
        lines += [f"{index}. {name}" for index, name in enumerate(undone, 1)]
    return "\n".join(lines)


def edit_message(message: str, notes: Sequence[str]) -> str:
    """A status line: what an edit did, then what the painter should know (warnings)."""
    return "\n".join([message, *(f"- warning: {note}" for note in notes)])


def row_offsets(lows: np.ndarray, highs: np.ndarray, middle: float, top: float, depth: float,
                gap: float) -> np.ndarray:
    """Offsets that lay boxes side by side along x, ``gap`` apart, the row centred on
    x = ``middle``, each box's top at y = ``top`` and its middle at z = ``depth``.

    Parameters
    ----------
    lows, highs : (k, 3) float arrays, the boxes' corners
    middle, top, depth, gap : float

    Returns
    -------
    (k, 3) float64 array, what to add to each box's points
    """
    lows, highs = np.asarray(lows, dtype=np.float64), np.asarray(highs, dtype=np.float64)
    widths = highs[:, 0] - lows[:, 0]
    lefts = middle - (widths.sum() + gap * (len(widths) - 1)) / 2 \
        + np.concatenate([[0.0], np.cumsum(widths[:-1] + gap)])
    return np.column_stack([lefts - lows[:, 0], top - highs[:, 1],
                            depth - (lows[:, 2] + highs[:, 2]) / 2])


def ring_points(centre: np.ndarray, normal: np.ndarray, radius: float,
                segments: int = RING_SEGMENTS) -> np.ndarray:
    """(segments, 2, 3) float32 array: the line segments of a circle of ``radius`` about
    ``centre`` in the plane normal to ``normal`` (the brush's outline on the surface)."""
    normal = np.asarray(normal, dtype=np.float64) / np.linalg.norm(normal)
    helper = np.eye(3)[np.argmin(np.abs(normal))]
    u = np.cross(normal, helper)
    u /= np.linalg.norm(u)
    v = np.cross(normal, u)
    angles = np.linspace(0.0, 2 * np.pi, segments + 1)
    points = centre + radius * (np.cos(angles)[:, None] * u + np.sin(angles)[:, None] * v)
    return np.stack([points[:-1], points[1:]], axis=1).astype(np.float32)


class ColouredMesh:
    """A mesh drawn as one viser sub-mesh per face label (viser's simple meshes take one
    colour each), each with only its own vertices.

    ``scene`` is whose scene it is drawn in: the server's (every tab) or one client's.
    """

    def __init__(self, scene: Any, name: str, faces: np.ndarray, labels: np.ndarray,
                 colours: Callable[[int], tuple[int, int, int]], vertices: np.ndarray) -> None:
        self.groups = []
        for label, ids in face_groups(labels).items():
            used, local = compact(faces[ids])
            handle = scene.add_mesh_simple(f"{name}/{label + 1}", vertices[used], local,
                                           color=colours(label), side="double", **PLAIN)
            self.groups.append((used, handle))

    def remove(self) -> None:
        """Take the mesh's sub-meshes out of the scene."""
        for _, handle in self.groups:
            handle.remove()


class LiveStroke:
    """A stroke being dragged, as the brush draws it before it is applied.

    ``rays`` are its pointer rays so far (the tab's ``stroke``), ``covered``
    the faces the dabs drawn cover, ``drawn`` how many rays those count; one
    thread at a time draws (``lock``).
    """

    def __init__(self, rays: list[tuple[np.ndarray, np.ndarray]], n_faces: int) -> None:
        self.rays = rays
        self.covered = np.zeros(n_faces, dtype=bool)
        self.drawn = 0
        self.lock = threading.Lock()


class Tab:
    """One browser tab's own controls and pointer state.

    The controls are viser client-scoped GUI elements placed in the shared
    panel's slots (``slots``: server-scoped folders by name), so that each
    tab paints with its own layer, tool and brush and sees its own status.

    Parameters
    ----------
    client : the viser client (one browser tab)
    slots : the shared panel's folders that hold this tab's controls
    layers : the layers to choose from (empty: the graph has none yet)
    radius : (step, largest, initial) brush radius, in the target's units
    """

    def __init__(self, client: Any, slots: dict[str, Any], layers: Sequence[str],
                 radius: tuple[float, float, float]) -> None:
        gui = client.gui
        self.client = client
        self.stroke: list[tuple[np.ndarray, np.ndarray]] = []
        # Where a pose drag began: the part's centre on screen and the angle then.
        self.turn_start: tuple[np.ndarray, float] | None = None
        # The source vertex of a marker pair being placed, with the layer it belongs to.
        self.pending_source_vertex: tuple[str, int] | None = None
        # (layer, source vertex per marker, point cloud) of the markers shown on a source.
        self.source_markers: tuple[str, np.ndarray, Any] | None = None
        self.pose_face: int | None = None
        self.target: ColouredMesh | None = None
        # The live brush: the stroke being dragged (None between strokes), and where the
        # ring was last drawn (point, normal).
        self.live: LiveStroke | None = None
        self.ring_at: tuple[np.ndarray, np.ndarray] | None = None
        with slots["status"]:
            self.status = gui.add_markdown("")
        with slots["tools"]:
            options = list(layers) or [NO_LAYER]
            self.layer = gui.add_dropdown("layer", options, initial_value=options[0])
            self.tool = gui.add_dropdown("tool", TOOLS, initial_value="paint")
            step, largest, initial = radius
            self.radius = gui.add_slider("brush radius", min=step, max=largest, step=step,
                                         initial_value=initial)
            self.mirror = gui.add_checkbox("mirror", False,
                                           hint="paint across the target's symmetry plane too")
            self.overlay = gui.add_dropdown("overlay", OVERLAYS, initial_value=OVERLAYS[0])
            self.legend = gui.add_html("")
        with slots["layer settings"]:
            self.mode = gui.add_dropdown("mode", LAYER_TYPES, initial_value=LAYER_TYPES[0])
            self.start = gui.add_number("start frame", 0, min=0, step=1)
            self.speed = gui.add_number("speed", 1.0, min=0.001, step=0.1)
            self.apply_layer = gui.add_button("apply mode and timing")
            self.remove_layer = gui.add_button("remove layer")
        with slots["markers"]:
            self.marker_list = gui.add_markdown("")
            self.marker_index = gui.add_number("pair to remove", 0, min=0, step=1)
            self.remove_marker = gui.add_button("remove pair")
            self.propose = gui.add_checkbox(
                "propose markers", False,
                hint="in the markers tool, show the pairs where new markers matter most")
            self.proposal_list = gui.add_markdown("")
            self.proposal_index = gui.add_number("proposal to accept", 0, min=0, step=1)
            self.accept_proposal = gui.add_button("accept proposal")
        with slots["pose"]:
            self.angle = gui.add_slider("angle", min=-180.0, max=180.0, step=1.0,
                                        initial_value=0.0)
            self.commit_pose = gui.add_button("commit pose")
            self.discard_pose = gui.add_button("discard pose")

    @property
    def client_id(self) -> int:
        """The viser client's id."""
        return int(self.client.client_id)

    def say(self, text: str) -> None:
        """Show ``text`` in the tab's status line."""
        with contextlib.suppress(RuntimeError):  # see disable
            self.status.content = text

    def disable(self, disabled: bool) -> None:
        """Disable the tab's buttons that edit (while an edit runs), or enable them."""
        # A closing tab's controls are removed by viser before it tells the app, and a
        # removed control refuses changes: a tab that closed has nothing to show.
        with contextlib.suppress(RuntimeError):
            for button in (self.apply_layer, self.remove_layer, self.remove_marker,
                           self.accept_proposal, self.commit_pose, self.discard_pose):
                button.disabled = disabled

    def chosen_layer(self) -> str | None:
        """The layer the tab paints, None while the graph has none."""
        layer = str(self.layer.value)
        return None if layer == NO_LAYER else layer

    def layer_name(self) -> str:
        """The layer the tab paints.

        Raises
        ------
        ValueError
            the graph has no layer yet.
        """
        layer = self.chosen_layer()
        if layer is None:
            raise ValueError("this graph has no layer yet: add one under 'add a layer', then "
                             "paint where it applies")
        return layer


class StudioApp:
    """The viser front end of a :class:`StudioModel`: scene, controls and playback.

    Parameters
    ----------
    model : the studio's state
    host, port : where the server listens (viser moves to the next free port
        when ``port`` is taken; :attr:`port` is the one it got)
    graph_name : the opened graph's file name; the name offered when saving
        is another, so that a save never replaces it unasked
    """

    def __init__(self, model: StudioModel, host: str = "127.0.0.1", port: int = 8080,
                 graph_name: str = "graph.json") -> None:
        import viser  # the web front end only; the engine runs without it

        self.model = model
        self.server = viser.ViserServer(host=host, port=port, verbose=False)
        self.port = self.server.get_port()
        # The result's frames and each layer's source's, held in the browser (see
        # playback.py); a pose preview is the result's frame "preview".
        self.result: HeldFrames | None = None
        self.preview: np.ndarray | None = None
        self.sources: dict[str, HeldFrames] = {}
        self.frame = 0
        self.tabs: dict[int, Tab] = {}
        # What is running, for the busy line; guarded, as pool threads and the event
        # loop start and finish edits.
        self.running: list[str] = []
        self.running_lock = threading.Lock()
        # When each tab's last click on each button ended, by what it started (_button).
        self.clicked: dict[str, float] = {}
        self.stopped = threading.Event()
        # The target's mesh, which the studio never changes: the brush reads it without
        # waiting for an edit to finish, and draws its dabs just off its surface.
        self.mesh = mesh = model.target_mesh()
        self.diagonal = float(np.linalg.norm(np.ptp(mesh.vertices, axis=0))) or 1.0
        self.lifted = mesh.vertices + LIFT * self.diagonal * vertex_normals(mesh.vertices,
                                                                            mesh.faces)
        model.mirror_plane()  # found now, so that a mirrored stroke's dabs need not wait
        # The result is drawn left of the target: the camera orbits the target, in the
        # middle of the canvas, and the control panel covers the canvas's right side.
        self.result_offset = -np.array([1.2 * float(np.ptp(mesh.vertices[:, 0]))
                                        + 0.1 * self.diagonal, 0.0, 0.0])
        self._build_gui(graph_name)
        self._frame_camera(mesh.vertices)
        top = np.array([0.0, mesh.vertices[:, 1].max() + 0.03 * self.diagonal, 0.0])
        middle = (mesh.vertices.min(axis=0) + mesh.vertices.max(axis=0)) / 2 * [1, 0, 1]
        self.server.scene.add_label("/labels/target", "target: paint here",
                                    position=tuple(middle + top), anchor="bottom-center")
        self.server.scene.add_label("/labels/result", "result",
                                    position=tuple(middle + top + self.result_offset),
                                    anchor="bottom-center")
        self.server.scene.on_click()(self._for_tab(self._on_click))
        self.server.scene.on_rect_select(modifier="shift")(self._for_tab(self._on_rectangle))
        self.refresh()
        self._show_busy()
        self.server.on_client_connect(self._connect)
        self.server.on_client_disconnect(self._disconnect)
        self.player = threading.Thread(target=self._play, name="studio-player", daemon=True)
        self.player.start()

    # -- controls ---------------------------------------------------------------------
    def _build_gui(self, graph_name: str) -> None:
        """The shared panel, top to bottom; each tab's own controls go in its slots."""
        gui, model = self.server.gui, self.model
        gui.add_markdown("**animsynth studio**: drag on the target to paint (shift-drag: a "
                         "rectangle; Page Up / Down: brush size); Ctrl+Z undoes, Ctrl+Shift+Z "
                         "redoes")
        self.busy = gui.add_markdown("")
        self.busy_bar = gui.add_progress_bar(100.0, animated=True, visible=False)
        self.slots = {"status": gui.add_folder(None)}
        self.undo = gui.add_button("undo")
        self.redo = gui.add_button("redo")
        self.history = gui.add_markdown("")
        self.slots["tools"] = gui.add_folder(None)
        self.source_heat = gui.add_checkbox("sources by indicator", True)
        # Each source is coloured by its flexibility over its own 95th percentile.
        self.source_legend = gui.add_html(legend_html(Legend(
            "sources: flexibility / its 95th percentile", 0.0, 1.0, open_top=True)))
        frames = model.animation().frames
        self.frame_slider = gui.add_slider("frame", min=0, max=max(len(frames) - 1, 1), step=1,
                                           initial_value=0)
        self.playing = gui.add_checkbox("play", True)
        self.slots["layer settings"] = gui.add_folder("layer settings")
        # Long or seldom used folders start closed, so that the status line and the tools
        # at the top stay in view; "add a layer" is open where the graph has no layer yet.
        with gui.add_folder("add a layer", expand_by_default=not model.layers):
            # A graph without layers offers the source it already transfers, whose layer
            # needs no new markers; a layered one a new creature.
            offered = [*model.warped_sources(), NEW_CREATURE][0] if not model.layers \
                else NEW_CREATURE
            self.new_source = gui.add_dropdown("source", [*model.source_candidates(), NEW_CREATURE],
                                               initial_value=offered)
            self.new_kind = gui.add_text("creature kind", "bird")
            self.new_motion = gui.add_text("creature motion", "default")
            self.new_mode = gui.add_dropdown("new mode", LAYER_TYPES, initial_value=LAYER_TYPES[0])
            self.add_layer = gui.add_button("add layer")
        self.slots["markers"] = gui.add_folder("markers", expand_by_default=False)
        self.slots["pose"] = gui.add_folder("pose")
        with gui.add_folder("files"):
            self.save_name = gui.add_text("save as", f"{Path(graph_name).stem}-edited.json")
            # Ticked for one save: an existing file (the opened graph too) is kept otherwise.
            self.overwrite = gui.add_checkbox("confirm overwrite", False)
            self.save = gui.add_button("save graph")
            self.export_name = gui.add_text("export as", "out/studio.glb")
            self.export = gui.add_button("export animation")
        with gui.add_folder("last edit", expand_by_default=False):
            self.run_report = gui.add_markdown("")
        # The command palette's hotkeys (viser has no raw key events); they are ignored
        # while a text field has the focus, so typing is not undone.
        undo_key = gui.add_command("undo", hotkey="Z", modifier="cmd/ctrl")
        redo_key = gui.add_command("redo", hotkey="Z", modifier="cmd/ctrl+shift")

        self.source_heat.on_update(self._guarded(lambda _: self.refresh()))
        self.source_heat.on_update(lambda _: setattr(self.source_legend, "visible",
                                                     self.source_heat.value))
        # viser's hotkeys have no [ and ]: page up and down size the brush instead.
        for label, key, factor in (("larger brush", "pageup", 1.25),
                                   ("smaller brush", "pagedown", 0.8)):
            gui.add_command(label, hotkey=key).on_trigger(
                functools.partial(self._brush_key, factor=factor))
        self.frame_slider.on_update(self._guarded(lambda _: self.show_frame(int(self.frame_slider.value))))
        for button, action in ((self.undo, self._undo), (self.redo, self._redo),
                               (self.add_layer, self._add_layer), (self.save, self._save),
                               (self.export, self._export)):
            button.on_click(self._button(action))
        undo_key.on_trigger(self._button(self._undo, key=True))
        redo_key.on_trigger(self._button(self._redo, key=True))
        self.commands = [undo_key, redo_key]

    def _connect(self, client: Any) -> None:
        """A new tab: its own controls, wired to it, and its target drawn."""
        with self.model.lock:
            step = round(0.005 * self.diagonal, 4)
            # A whole number of steps, and never above what the model paints with: rounded
            # to four places, 0.3 of the diagonal could be a little more.
            largest = min(step * np.floor(MAX_BRUSH * self.diagonal / step),
                          MAX_BRUSH * self.diagonal)
            tab = Tab(client, self.slots, self.model.layers,
                      (step, largest, round(0.05 * self.diagonal, 4)))
            self.tabs[tab.client_id] = tab
            for control in (tab.layer, tab.overlay, tab.tool, tab.propose):
                control.on_update(lambda _, tab=tab: self._attempt(tab, self.refresh_tab))
            tab.angle.on_update(lambda _, tab=tab: self._attempt(tab, self._preview_pose))
            tab.radius.on_update(lambda _, tab=tab: self._attempt(tab, self._draw_ring, None))
            for button, action in ((tab.apply_layer, self._apply_layer),
                                   (tab.remove_layer, self._remove_layer),
                                   (tab.remove_marker, self._remove_marker),
                                   (tab.accept_proposal, self._accept_proposal),
                                   (tab.commit_pose, self._commit_pose),
                                   (tab.discard_pose, self._discard_pose)):
                button.on_click(self._button(action))
            self._attempt(tab, self.refresh_tab)
            tab.say("no edit from this tab yet" if self.model.layers
                    else "this graph has no layer yet: add one under 'add a layer', then paint "
                         "where it applies")
        self._show_busy()

    def _disconnect(self, client: Any) -> None:
        # The tab's stroke goes with it: a drag it had not finished is never applied.
        self.tabs.pop(int(client.client_id), None)

    def _frame_camera(self, vertices: np.ndarray) -> None:
        # The creatures and most scanned meshes are y-up. The camera orbits the target
        # (what is painted), seen from the front and a little above, far enough back that
        # the result on its left and the sources' row below are in view (FRAMED).
        self.server.scene.set_up_direction("+y")
        camera = self.server.initial_camera
        centre = (vertices.min(axis=0) + vertices.max(axis=0)) / 2
        boxes = [(vertices.min(axis=0), vertices.max(axis=0)),
                 (vertices.min(axis=0) + self.result_offset,
                  vertices.max(axis=0) + self.result_offset)]
        boxes += [(low + offset, high + offset) for offset, (low, high)
                  in zip(self.source_offsets().values(), self.source_boxes().values())]
        lows, highs = np.array([low for low, _ in boxes]), np.array([high for _, high in boxes])
        extents = {"left": centre[0] - lows[:, 0].min(), "right": highs[:, 0].max() - centre[0],
                   "above": highs[:, 1].max() - centre[1], "below": centre[1] - lows[:, 1].min()}
        tan_half = np.tan(camera.fov / 2)
        distance = max(extent / (FRAMED[side] * tan_half * (CANVAS_ASPECT if side in
                                                            ("left", "right") else 1.0))
                       for side, extent in extents.items())
        direction = np.array([0.0, 0.2, 1.0]) / np.linalg.norm([0.0, 0.2, 1.0])
        camera.look_at = tuple(centre)
        camera.position = tuple(centre + direction * distance)

    # -- running callbacks ---------------------------------------------------------------
    def _guarded(self, callback: Callable[[Any], None]) -> Callable[[Any], None]:
        """A shared control's callback, an error printed instead of ending the server."""
        def guarded(event: Any) -> None:
            try:
                callback(event)
            except Exception:  # keep serving; the traceback says what went wrong
                traceback.print_exc()
        return guarded

    def _attempt(self, tab: Tab, action: Callable[..., None], *args: Any) -> None:
        """Run a tab's action, any error shown in its status line instead of ending the
        server."""
        try:
            action(tab, *args)
        except (ValueError, TypeError, KeyError, GraphError) as error:
            tab.say(f"rejected: {error}")
        except Exception:  # a bug: keep serving, but say so and keep the traceback
            traceback.print_exc()
            tab.say("internal error (traceback on the server's console)")

    def _for_tab(self, handler: Callable[..., None]) -> Callable[[Any], None]:
        """A pointer event's callback: the handler, given the tab the event came from
        (none when the tab has gone)."""
        def for_tab(event: Any) -> None:
            tab = self.tabs.get(event.client_id)
            if tab is not None:
                self._attempt(tab, handler, event)
        return for_tab

    def _button(self, action: Callable[[Tab], None],
                key: bool = False) -> Callable[[Any], Awaitable[None]]:
        """A button's (or, with ``key``, a hotkey's) callback: ``action`` runs in a thread
        for the tab that clicked, unless an edit is running (the click is refused and
        the tab told), or the edit of the tab's last click on the same button ended a
        double click's time ago (the second click of a double click is the first one's,
        even when its edit was quick; a key pressed twice means twice).

        It is async so that viser runs it on its event loop, clicks in the order they
        came, each seeing what the one before started.
        """
        async def clicked(event: Any) -> None:
            tab = self.tabs.get(event.client_id)
            if tab is None:
                return
            what = f"{event.target.label} (tab {tab.client_id})"
            now = time.monotonic()
            double = not key and now - self.clicked.get(what, -np.inf) < DOUBLE_CLICK_SECONDS
            self.clicked[what] = now  # and again when its edit ends (_run)
            if not self._start(what, exclusive=True):
                tab.say(f"busy with {', '.join(self.running)}: wait until it is done")
            elif double:  # counted and done at once, so that no other edit starts between
                self._finish(what)
            else:
                threading.Thread(target=self._run, args=(tab, what, action), daemon=True).start()
        return clicked

    def _start(self, what: str, exclusive: bool) -> bool:
        """Count an edit as running (``exclusive``: only if none is); whether it was."""
        with self.running_lock:
            if exclusive and self.running:
                return False
            self.running.append(what)
        self._show_busy()
        return True

    def _finish(self, what: str) -> None:
        """Count an edit counted by :meth:`_start` as done."""
        with self.running_lock:
            self.running.remove(what)
        self._show_busy()

    def _run(self, tab: Tab, what: str, action: Callable[..., None], *args: Any) -> None:
        """Run an action counted as running (see :meth:`_start`), then count it done."""
        try:
            self._attempt(tab, action, *args)
        finally:
            self.clicked[what] = time.monotonic()
            self._finish(what)

    def _queued(self, tab: Tab, what: str, action: Callable[..., None], *args: Any) -> None:
        """Run a pointer edit in this thread: it waits for the edit running, if any, on
        the model's lock, rather than being refused (its dabs are the user's work)."""
        self._start(what, exclusive=False)
        self._run(tab, what, action, *args)

    def _show_busy(self) -> None:
        """The busy line and the buttons' state, from what is running."""
        # Under the lock, so that two threads do not show their states out of order.
        with self.running_lock:
            busy = bool(self.running)
            self.busy.content = f"**working**: {', '.join(self.running)}" if busy else "**idle**"
            self.busy_bar.visible = busy
            for button in (self.add_layer, self.save, self.export, *self.commands):
                button.disabled = busy
            self.undo.disabled = busy or not self.model.history.done
            self.redo.disabled = busy or not self.model.history.undone
            for tab in self.live_tabs():
                tab.disable(busy)

    def live_tabs(self) -> list[Tab]:
        """The tabs whose browser is still connected (viser forgets a closing tab's client
        first, then removes its controls, then tells the app)."""
        clients = self.server.get_clients()
        return [tab for tab in list(self.tabs.values()) if tab.client_id in clients]

    # -- drawing ----------------------------------------------------------------------
    def refresh(self) -> None:
        """Redraw everything that depends on node values: sources, result, history, and
        every tab's target and markers."""
        with self.model.lock:
            self.show_sources()
            self._show_frame(self.frame)
            self.history.content = history_text(*self.model.history.names(HISTORY_SHOWN))
            for tab in self.live_tabs():
                self._attempt(tab, self.refresh_tab)

    def refresh_tab(self, tab: Tab) -> None:
        """Redraw what one tab shows of its own: its layer list and settings, its target
        and its layer's markers."""
        with self.model.lock:
            layers = self.model.layers or [NO_LAYER]
            if tab.layer.options != tuple(layers):
                tab.layer.options = layers
            if tab.layer.value not in layers:
                tab.layer.value = layers[0]
            layer = tab.chosen_layer()
            if layer is not None and self.model.chains[layer].layer_node:
                settings = self.model.layer_settings(layer)
                tab.mode.value, tab.start.value, tab.speed.value = (
                    settings["mode"], settings["start"], settings["speed"])
            self.show_target(tab)
            self.show_markers(tab)

    def show_target(self, tab: Tab) -> None:
        """Draw a tab's target mesh coloured by its overlay, or, while it edits a pose,
        with the part that turns in the layer's colour."""
        mesh = self.model.target_mesh()
        overlay, layer = str(tab.overlay.value), tab.chosen_layer()
        labels = np.full(len(mesh.faces), -1) if layer is None \
            else self.model.labels(overlay, layer)
        if tab.tool.value == "pose" and tab.pose_face is not None and layer is not None:
            overlay, labels = "selection", np.full(len(mesh.faces), -1)
            labels[self.model.pose_faces] = self.model.colours[layer]
        legend = None if layer is None else self.model.legend(overlay, layer)
        tab.legend.content = "" if legend is None else legend_html(legend)
        if tab.target is not None:
            tab.target.remove()
        tab.target = ColouredMesh(tab.client.scene, "/target", mesh.faces, labels,
                                  lambda label: label_colour(overlay, label), mesh.vertices)
        for _, handle in tab.target.groups:
            handle.on_drag("left")(self._on_drag)

    def source_boxes(self) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """Each layer's source's bounding box over all its frames (a gallop that moves
        forward takes its whole path), by layer."""
        boxes = {}
        for layer in self.model.layers:
            if self.model.chains[layer].source:
                frames = self.model.source_animation(layer).frames.reshape(-1, 3)
                boxes[layer] = (frames.min(axis=0), frames.max(axis=0))
        return boxes

    def source_offsets(self) -> dict[str, np.ndarray]:
        """Where each layer's source is drawn: side by side in a row under the target and
        the result, centred under both, never overlapping (:func:`row_offsets`)."""
        target = self.model.target_mesh().vertices
        boxes = self.source_boxes()
        if not boxes:
            return {}
        lows, highs = (np.array([box[i] for box in boxes.values()]) for i in (0, 1))
        middle = (target[:, 0].min() + target[:, 0].max() + self.result_offset[0]) / 2
        top = target[:, 1].min() - 0.1 * self.diagonal
        offsets = row_offsets(lows, highs, middle, top, float(target[:, 2].mean()),
                              0.05 * self.diagonal)
        return dict(zip(boxes, offsets))

    def show_sources(self) -> None:
        """Draw each layer's source, by its indicator when asked (blue stiff, red flexible).

        A source whose animation and colours are those already held in the browser
        stays there (moved, when the row was rearranged); the others are drawn anew.
        """
        offsets = self.source_offsets()
        for layer in set(self.sources) - set(offsets):
            self.sources.pop(layer).remove()
        for layer, offset in offsets.items():
            animation = self.model.source_animation(layer)
            indicator = self.model.source_indicator(layer)
            by_indicator = bool(self.source_heat.value) and indicator is not None
            # Plain, a source is drawn in its layer's colour.
            overlay = "indicator" if by_indicator else "scribbles"
            labels = heat_labels(relative(indicator)) if by_indicator \
                else np.full(len(animation.reference.faces), self.model.colours[layer])
            made_of = (animation.frames, animation.reference.vertices, labels)
            held = self.sources.get(layer)
            if held is not None and held.holds(made_of):
                held.move_to(offset)
                continue
            if held is not None:
                held.remove()
            self.sources[layer] = HeldFrames(
                self.server.scene, f"/sources/{layer}",
                functools.partial(self._draw_source, animation, labels, overlay), made_of,
                tuple(offset))
            low, high = self.source_boxes()[layer]
            self.server.scene.add_label(
                f"/sources/{layer}/label",
                f"{node_of(self.model.chains[layer].source)}",
                position=((low[0] + high[0]) / 2, high[1] + 0.02 * self.diagonal,
                          (low[2] + high[2]) / 2), anchor="bottom-center")

    def _draw_source(self, animation: Any, labels: np.ndarray, overlay: str, node: str,
                     key: int | str) -> ColouredMesh:
        """One frame of a source (``"rest"``: its rest pose), coloured by face label."""
        vertices = animation.reference.vertices if key == "rest" else animation.frames[key]
        return ColouredMesh(self.server.scene, node, animation.reference.faces, labels,
                            lambda label: label_colour(overlay, label), vertices)

    def show_markers(self, tab: Tab) -> None:
        """Show a tab's layer's marker pairs on the target and its source, numbered as the
        marker list numbers them in the markers tool (the sources at rest), and the source
        vertex of a pair being placed."""
        layer = tab.chosen_layer()
        chain = None if layer is None else self.model.chains[layer]
        scene = tab.client.scene
        for node in ("/markers", "/marker_numbers", "/proposals"):  # the last layer's
            scene.remove_by_name(node)
        tab.source_markers = None
        tab.proposal_list.content = ""
        if chain is None or chain.markers is None or chain.source_mesh is None:
            tab.marker_list.content = "this layer has no markers node"
            return
        pairs = self.model.markers(layer)
        source_mesh = self.model.value(chain.source_mesh)
        offset = self.source_offsets().get(layer, np.zeros(3))
        target = self.mesh.vertices[pairs[:, 1]]
        size = MARKER_SIZE * self.diagonal
        scene.add_frame("/markers", show_axes=False)
        scene.add_point_cloud("/markers/target", target, MARKER_COLOUR, point_size=size,
                              point_shape="circle")
        # Kept, so that the source's markers move with its frames (see show_frame).
        shown = self.source_shown(layer) if layer in self.sources else source_mesh.vertices
        tab.source_markers = (layer, pairs[:, 0], scene.add_point_cloud(
            "/markers/source", shown[pairs[:, 0]], MARKER_COLOUR,
            point_size=size, point_shape="circle", precision="float32", position=tuple(offset)))
        # Numbered in the markers tool (where a pair is removed by its number); while
        # painting, the numbers would hide the paint.
        numbered = [("target", target), ("source", source_mesh.vertices[pairs[:, 0]] + offset)] \
            if tab.tool.value == "markers" else []
        scene.add_frame("/marker_numbers", show_axes=False)
        for where, points in numbered:
            for index, point in enumerate(points):
                scene.add_label(f"/marker_numbers/{where}/{index}", str(index),
                                position=tuple(point), font_screen_scale=0.6,
                                anchor="bottom-left")
        if tab.pending_source_vertex is not None and tab.pending_source_vertex[0] == layer:
            vertex = tab.pending_source_vertex[1]
            point = source_mesh.vertices[vertex] + offset
            scene.add_point_cloud("/markers/picked", point[None], PICKED_COLOUR,
                                  point_size=2 * size, point_shape="circle")
            scene.add_label("/marker_numbers/picked", f"source vertex {vertex}",
                            position=tuple(point), anchor="bottom-right")
        listed = ", ".join(f"{i}: {s}->{t}" for i, (s, t) in enumerate(pairs.tolist()))
        tab.marker_list.content = f"{len(pairs)} pairs (source->target vertex): {listed}"
        if tab.propose.value and tab.tool.value == "markers":
            self.show_proposals(tab, layer, source_mesh, offset)

    def show_proposals(self, tab: Tab, layer: str, source_mesh: Any, offset: np.ndarray) -> None:
        """Mark the pairs proposed for a tab's layer on its source (at rest, drawn at
        ``offset``) and the target, numbered P0 (the most important) on, and list them."""
        pairs = self.model.proposed_markers(layer)
        if not len(pairs):
            tab.proposal_list.content = "no proposals: nowhere else on the source bends"
            return
        scene = tab.client.scene
        scene.add_frame("/proposals", show_axes=False)
        for where, vertices in (("source", source_mesh.vertices[pairs[:, 0]] + offset),
                                ("target", self.mesh.vertices[pairs[:, 1]])):
            scene.add_point_cloud(f"/proposals/{where}/points", vertices, PROPOSAL_COLOUR,
                                  point_size=PROPOSAL_SIZE * MARKER_SIZE * self.diagonal,
                                  point_shape="diamond", precision="float32")
            for index, point in enumerate(vertices):
                scene.add_label(f"/proposals/{where}/P{index}", f"P{index}",
                                position=tuple(point), font_screen_scale=0.6,
                                anchor="top-right")
        listed = ", ".join(f"P{i}: {s}->{t}" for i, (s, t) in enumerate(pairs.tolist()))
        tab.proposal_list.content = (f"{len(pairs)} proposals, most important first "
                                     f"(source->target vertex): {listed}")

    def show_frame(self, frame: int) -> None:
        """Show one frame of the result, and the frame each source plays then."""
        with self.model.lock:  # a scrub arrives on its own thread; edits rebuild the sources
            self._show_frame(frame)

    def _show_frame(self, frame: int) -> None:
        animation = self.model.animation()
        self.frame = frame % len(animation.frames)
        if self.result is None or not self.result.holds((animation.frames,)):
            if self.result is not None:
                self.result.remove()
            self.result = HeldFrames(self.server.scene, "/result",
                                     functools.partial(self._draw_result, animation),
                                     (animation.frames,), tuple(self.result_offset))
        self.result.show(self.frame)
        # Markers are placed on the rest pose: a tab in the markers tool sees its sources
        # still, but the sources are shared, so they rest while any tab places markers.
        tabs = self.live_tabs()
        at_rest = any(tab.tool.value == "markers" for tab in tabs)
        for layer, source in self.sources.items():
            source.show("rest" if at_rest else self.model.source_frame(layer, self.frame))
        for tab in tabs:
            if tab.source_markers is not None and tab.source_markers[0] in self.sources:
                layer, vertices, cloud = tab.source_markers
                cloud.points = self.source_shown(layer)[vertices].astype(np.float32)

    def source_shown(self, layer: str) -> np.ndarray:
        """(n, 3) array, the vertices of the frame of a layer's source on screen."""
        animation, key = self.model.source_animation(layer), self.sources[layer].shown
        return animation.reference.vertices if key in ("rest", None) else animation.frames[key]

    def _draw_result(self, animation: Any, node: str, key: int | str) -> Any:
        """One frame of the result (``"preview"``: the pose preview's frame)."""
        vertices = self.preview if key == "preview" else animation.frames[key]
        return self.server.scene.add_mesh_simple(
            f"{node}/mesh", np.asarray(vertices, dtype=np.float32), animation.reference.faces,
            color=RESULT_COLOUR, side="double", **PLAIN)

    def shown_result(self) -> np.ndarray:
        """(n, 3) float32 array, the vertices of the result's frame on screen (or of the
        pose preview)."""
        return np.asarray(self.result.drawn().vertices)

    # -- pointer ----------------------------------------------------------------------
    def _on_click(self, tab: Tab, event: Any) -> None:
        tool = str(tab.tool.value)
        if tool in ("paint", "erase"):
            rays = [(np.asarray(event.ray_origin), np.asarray(event.ray_direction))]
            self._draw_ring(tab, pick_face(self.mesh.vertices, self.mesh.faces, *rays[0]))
            self._queued(tab, f"{tool} dab (tab {tab.client_id})", self._finish_stroke, rays)
        elif tool == "markers":
            self._place_marker(tab, np.asarray(event.ray_origin), np.asarray(event.ray_direction))
        else:
            mesh = self.model.target_mesh()
            hit = pick_face(mesh.vertices, mesh.faces, event.ray_origin, event.ray_direction)
            if hit is None:
                tab.say("the click missed the target")
                return
            tab.pose_face = hit.face
            self._preview_pose(tab)
            self.show_target(tab)  # the part that turns

    async def _on_drag(self, event: Any) -> None:
        # Async, so that viser delivers the phases in order; what takes time (the paint,
        # the pose preview) runs in a thread, so that the event loop keeps serving.
        tab = self.tabs.get(event.client_id)
        if tab is not None:
            self._attempt(tab, self._drag_phase, event)

    def _drag_phase(self, tab: Tab, event: Any) -> None:
        if tab.tool.value == "pose":
            self._turn(tab, event)
            return
        if tab.tool.value not in ("paint", "erase"):
            return
        if event.phase == "start":
            tab.stroke = []
            tab.live = LiveStroke(tab.stroke, len(self.mesh.faces))
        tab.stroke.append(pointer_ray(view_of(event.client.camera), event.end_screen_pos))
        if event.phase != "end" and tab.live is not None:
            threading.Thread(target=self._show_dabs, args=(tab, tab.live), daemon=True).start()
        else:
            # A thread still drawing the stroke's dabs draws no more.
            rays, tab.stroke, tab.live = tab.stroke, [], None
            # viser ends the drags of a tab that closes, after it is gone from the clients:
            # that stroke was never finished, and is not applied.
            if event.client_id not in self.server.get_clients():
                return
            what = f"{tab.tool.value} stroke (tab {tab.client_id})"
            threading.Thread(target=self._queued, args=(tab, what, self._finish_stroke, rays),
                             daemon=True).start()

    def _turn(self, tab: Tab, event: Any) -> None:
        """In the pose tool, a drag on the target turns the part by the angle the pointer
        sweeps about the part's centre on screen (through the angle slider, which previews)."""
        if tab.pose_face is None or not len(self.model.pose_faces):
            return
        camera = view_of(event.client.camera)
        if event.phase == "start":
            mesh = self.model.target_mesh()
            centre = face_centroids(mesh.vertices, mesh.faces[self.model.pose_faces]).mean(axis=0)
            tab.turn_start = (project(camera, centre[None])[0][0], float(tab.angle.value))
        elif tab.turn_start is not None:
            centre, angle = tab.turn_start
            swept = screen_turn(centre, pixels_of(camera, event.start_screen_pos),
                                pixels_of(camera, event.end_screen_pos))
            # Setting the slider previews the pose at once (viser calls its callback).
            turned = float(np.clip(angle + swept, -180.0, 180.0))
            threading.Thread(target=setattr, args=(tab.angle, "value", turned),
                             daemon=True).start()

    def _finish_stroke(self, tab: Tab, rays: list[tuple[np.ndarray, np.ndarray]]) -> None:
        erase = tab.tool.value == "erase"
        try:
            edit = self.model.paint_stroke(tab.layer_name(), rays, float(tab.radius.value),
                                           erase=erase, mirror=bool(tab.mirror.value))
            self._painted(tab, edit, erase, "the stroke missed the target", "")
        finally:
            # The target now shows the stroke (or why not): its dabs and the ring go,
            # unless the tab is dragging the next stroke already.
            if tab.live is None:
                tab.ring_at = None
                for node in ("/brush/dabs", "/brush/ring"):
                    tab.client.scene.remove_by_name(node)

    # -- the live brush -----------------------------------------------------------------
    def _show_dabs(self, tab: Tab, live: LiveStroke) -> None:
        """Draw the dabs that a stroke being dragged covers so far, and the ring where the
        pointer is; run in a thread for each move, one at a time per stroke (a move that
        arrives while dabs are drawn is drawn by the thread drawing them). Nothing here
        waits: the event loop that delivers the moves never does."""
        while live is tab.live and live.drawn < len(live.rays):
            if not live.lock.acquire(blocking=False):
                return
            try:
                if live is tab.live:
                    self._draw_dabs(tab, live)
            finally:
                live.lock.release()

    def _draw_dabs(self, tab: Tab, live: LiveStroke) -> None:
        # Only the moves not drawn yet, from the last one drawn (the sweep between them):
        # what the whole stroke covers is the union, as paint_stroke will apply it.
        count, radius = len(live.rays), float(tab.radius.value)
        mirror = self.model.symmetry if tab.mirror.value else None
        faces = brushed_faces(self.mesh.vertices, self.mesh.faces,
                              live.rays[max(live.drawn - 1, 0):count], radius, mirror)
        live.covered[faces] = True
        live.drawn = count
        used, local = compact(self.mesh.faces[np.flatnonzero(live.covered)])
        # Paint not yet applied is the layer's colour, lighter; erasing shows the plain mesh.
        layer = tab.chosen_layer()
        colour = BASE_COLOUR if tab.tool.value == "erase" or layer is None else tuple(
            (c + 255) // 2 for c in label_colour("scribbles", self.model.colours[layer]))
        if len(used):
            tab.client.scene.add_mesh_simple("/brush/dabs", self.lifted[used], local,
                                             color=colour, side="double", **PLAIN)
        self._draw_ring(tab, pick_face(self.mesh.vertices, self.mesh.faces, *live.rays[count - 1]))

    def _draw_ring(self, tab: Tab, hit: Hit | None) -> None:
        """The brush's outline where a ray met the target, or (no hit given) where it last
        did, at the tab's radius (a hotkey resized it). viser reports no pointer moves
        without a button held: the ring follows drags and clicks, until they are applied."""
        if hit is not None:
            a, b, c = self.mesh.vertices[self.mesh.faces[hit.face]]
            tab.ring_at = (hit.point, np.cross(b - a, c - a))
        if tab.ring_at is None:
            return
        point, normal = tab.ring_at
        normal = normal / np.linalg.norm(normal)
        tab.client.scene.add_line_segments(
            "/brush/ring", ring_points(point + LIFT * self.diagonal * normal, normal,
                                       float(tab.radius.value)),
            RING_COLOUR, thickness=2.0, thickness_units="screen")

    async def _brush_key(self, event: Any, factor: float) -> None:
        """A brush hotkey's callback (see :meth:`_resize_event`).

        It is async so that viser runs it on its event loop, presses in the order they
        came, each seeing the radius the one before set: a held key repeats, and in
        viser's thread pool two presses could read the same radius and count once.
        """
        tab = self.tabs.get(event.client_id)
        if tab is not None:
            self._attempt(tab, self._resize_event, event, factor)

    def _resize_event(self, tab: Tab, event: Any, factor: float) -> None:
        """Make the tab's brush larger or smaller (a hotkey) by ``factor``, in whole steps of
        the slider and within its range."""
        step = tab.radius.step
        now = round(float(tab.radius.value) / step)
        steps = round(now * factor)
        # A brush a step or two wide would round back to its own size: it changes by a
        # step at least.
        if steps == now:
            steps += 1 if factor > 1 else -1
        tab.radius.value = min(max(steps, 1) * step, tab.radius.max)

    def _on_rectangle(self, tab: Tab, event: Any) -> None:
        if tab.tool.value not in ("paint", "erase"):
            tab.say("a rectangle paints or erases; choose that tool")
            return
        self._queued(tab, f"{tab.tool.value} rectangle (tab {tab.client_id})",
                     self._paint_rectangle, event)

    def _paint_rectangle(self, tab: Tab, event: Any) -> None:
        erase = tab.tool.value == "erase"
        camera = view_of(event.client.camera)
        edit = self.model.paint_rectangle(tab.layer_name(), camera,
                                          pixels_of(camera, event.screen_min),
                                          pixels_of(camera, event.screen_max), erase=erase)
        self._painted(tab, edit, erase, "the rectangle took no faces", " (rectangle)")

    def _painted(self, tab: Tab, edit: Edit | None, erase: bool, missed: str, how: str) -> None:
        if edit is None:
            self.run_report.content = f"**{'erase' if erase else 'paint'}**: {missed}, so nothing ran"
            tab.say(missed)
            return
        if edit.result is None:
            self.run_report.content = describe_edit(edit)
            tab.say(f"nothing changed: those faces of `{edit.node_id}` already were "
                    f"{'erased' if erase else 'painted'}")
            return
        self._after_edit(tab, edit, edit_message(
            f"{'erased' if erase else 'painted'} {len(edit.faces)} faces of `{edit.node_id}`{how}",
            edit.notes))

    def _place_marker(self, tab: Tab, origin: np.ndarray, direction: np.ndarray) -> None:
        """A click on the source's rest pose holds a vertex; one on the target adds the pair."""
        layer = tab.layer_name()
        chain = self.model.chain(layer, "markers", "source_mesh")
        source_mesh = self.model.value(chain.source_mesh)
        target_mesh = self.model.target_mesh()
        offset = self.source_offsets().get(layer, np.zeros(3))
        on_source = pick_face(source_mesh.vertices + offset, source_mesh.faces, origin, direction)
        on_target = pick_face(target_mesh.vertices, target_mesh.faces, origin, direction)
        if on_source and (on_target is None or on_source.distance < on_target.distance):
            vertex = nearest_corner(source_mesh.vertices + offset, source_mesh.faces, on_source)
            tab.pending_source_vertex = (layer, vertex)
            self.show_markers(tab)  # the vertex, highlighted
            tab.say(f"source vertex {vertex}: now click the target vertex it matches")
        elif on_target and tab.pending_source_vertex and tab.pending_source_vertex[0] == layer:
            target_vertex = nearest_corner(target_mesh.vertices, target_mesh.faces, on_target)
            self._queued(tab, f"marker pair (tab {tab.client_id})", self._add_marker,
                         tab.pending_source_vertex[1], target_vertex)
        else:
            tab.say("click a vertex of the layer's source first (bottom row)")

    def _add_marker(self, tab: Tab, source_vertex: int, target_vertex: int) -> None:
        edit = self.model.add_marker(tab.layer_name(), source_vertex, target_vertex)
        tab.pending_source_vertex = None
        self._after_edit(tab, edit, f"marker pair added to `{edit.node_id}`")

    # -- buttons ------------------------------------------------------------------------
    def _after_edit(self, tab: Tab, edit: Edit, message: str) -> None:
        self.refresh()
        # The status is set last, so that a reader who sees it sees the redrawn scene too.
        self.run_report.content = describe_edit(edit)
        tab.say(message)

    def _undo(self, tab: Tab) -> None:
        self._after_restore(tab, self.model.undo(), "undo")

    def _redo(self, tab: Tab) -> None:
        self._after_restore(tab, self.model.redo(), "redo")

    def _after_restore(self, tab: Tab, edit: Edit | None, verb: str) -> None:
        if edit is None:
            self.run_report.content = f"**{verb}**: nothing to {verb}, so nothing ran"
            tab.say(f"nothing to {verb}")
            return
        for each in self.live_tabs():
            each.pose_face = None  # the graph they picked a part on is gone
        self._after_edit(tab, edit, f"{verb}: {edit.changes['restored']}")

    def _apply_layer(self, tab: Tab) -> None:
        edit = self.model.set_layer(tab.layer_name(), mode=str(tab.mode.value),
                                    start=int(tab.start.value), speed=float(tab.speed.value))
        self._after_edit(tab, edit, f"`{edit.node_id}`: {edit.changes or 'unchanged'}")

    def _remove_layer(self, tab: Tab) -> None:
        edit = self.model.remove_layer(tab.layer_name())
        self._after_edit(tab, edit, f"removed layer `{edit.node_id}` "
                                    f"({len(edit.changes['removed'])} nodes)")

    def _add_layer(self, tab: Tab) -> None:
        choice = str(self.new_source.value)
        source: str | dict[str, Any] = choice if choice != NEW_CREATURE else {
            "kind": str(self.new_kind.value), "motion": str(self.new_motion.value)}
        edit = self.model.add_layer(source, mode=str(self.new_mode.value))
        self.new_source.options = [*self.model.source_candidates(), NEW_CREATURE]
        tab.layer.options = self.model.layers
        tab.layer.value = self.model.layers[-1]
        self._after_edit(tab, edit, f"added layer `{edit.node_id}`: paint where it applies")

    def _remove_marker(self, tab: Tab) -> None:
        edit = self.model.remove_marker(tab.layer_name(), tab.marker_index.value)
        self._after_edit(tab, edit, f"marker pair removed from `{edit.node_id}`")

    def _accept_proposal(self, tab: Tab) -> None:
        index = tab.proposal_index.value
        edit = self.model.accept_proposal(tab.layer_name(), index)
        source_vertex, target_vertex = edit.changes["pairs"][-1]
        self._after_edit(tab, edit, f"proposal P{index} accepted: marker pair "
                                    f"{source_vertex}->{target_vertex} added to `{edit.node_id}`")

    def _pose_arguments(self, tab: Tab) -> tuple[Any, ...]:
        if tab.pose_face is None:
            raise ValueError("choose the pose tool and click a stiff part of the target first")
        camera = view_of(tab.client.camera)
        # View-to-world, columns right, up and towards the viewer: the pose node's view.
        view = camera_basis(camera.eye, camera.center, camera.up).T
        return tab.layer_name(), tab.pose_face, float(tab.angle.value), view, self.frame

    def _preview_pose(self, tab: Tab) -> None:
        if tab.tool.value != "pose" or tab.pose_face is None:
            return
        self.playing.value = False
        self.preview = self.model.preview_pose(*self._pose_arguments(tab))
        if "preview" in self.result.nodes:
            # Only the vertices change from one preview to the next: send those alone.
            self.result.drawn("preview").vertices = self.preview.astype(np.float32)
        self.result.show("preview")
        self.run_report.content = "**pose preview**\n\n" + describe_run(*self.model.last_preview)
        tab.say(f"pose: {len(self.model.pose_faces)} faces turned {tab.angle.value:.0f} degrees "
                "(not committed)")

    def _commit_pose(self, tab: Tab) -> None:
        edit = self.model.commit_pose(*self._pose_arguments(tab))
        tab.pose_face = None
        self._after_edit(tab, edit, f"pose committed as `{edit.node_id}`")

    def _discard_pose(self, tab: Tab) -> None:
        self.model.discard_pose()
        tab.pose_face = None
        self.refresh()
        tab.say("pose preview discarded")

    def _save(self, tab: Tab) -> None:
        try:
            path = self.model.save(str(self.save_name.value), overwrite=bool(self.overwrite.value))
        finally:
            self.overwrite.value = False  # a confirmation is good for one save
        tab.say(f"saved {path.name}")

    def _export(self, tab: Tab) -> None:
        edit = self.model.export(str(self.export_name.value))
        self.run_report.content = describe_edit(edit)
        tab.say(f"exported {edit.node_id}")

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
