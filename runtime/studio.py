"""The studio: a local web app over one long-lived session of a graph (SPEC section 8).

``animsynth studio GRAPH.json`` shows the target mesh of the graph's
``scribble`` nodes, each layer's scribble in its own colour (or the chosen
layer's selection or blending weights), and the result animation playing
beside it. Clicking the target paints or erases the chosen layer's scribble
with a brush; each stroke sets that one scribble node's parameters, re-runs
the session (only what is downstream recomputes, thanks to its caches) and
reports which nodes recomputed and how long they took.

The module has two halves:

- plain functions and :class:`StudioModel`, which know nothing of the
  browser: ray picking, brush selection, colouring and scribble edits on a
  :class:`~animsynth.runtime.session.Session`; they are what the tests call;
- :class:`StudioApp`, the viser wiring: scene meshes, GUI controls and the
  playback thread. viser is imported only there, so the engine does not
  need it.

Like the rest of ``runtime/`` this imports no geometry: node values are used
through their attributes (a mesh's ``vertices``/``faces``, an animation's
``frames``/``fps``), and port types are compared by name.
"""

from __future__ import annotations

import threading
import time
import traceback
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import networkx as nx
import numpy as np

from animsynth.graph import registry
from animsynth.graph.errors import GraphError, Problem
from animsynth.graph.fileformat import save_graph
from animsynth.graph.model import Graph, OutputRef
from animsynth.runtime.session import RunResult, Session

SCRIBBLE_TYPE = "scribble"
# Tab10-like colours: distinct on a grey mesh and in the order layers are listed.
PALETTE = [(31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189),
           (140, 86, 75), (227, 119, 194), (188, 189, 34), (23, 190, 207)]
BASE_COLOUR = (190, 190, 190)
WEIGHT_BINS = 8
OVERLAYS = ("scribbles", "selection", "weights")


# -- picking and brushing -----------------------------------------------------------------

@dataclass(frozen=True)
class Hit:
    """Where a ray first meets a mesh: the face, the point and the distance along the ray."""

    face: int
    point: np.ndarray
    distance: float


def pick_face(vertices: np.ndarray, faces: np.ndarray, origin: Sequence[float],
              direction: Sequence[float]) -> Hit | None:
    """The nearest face a ray hits (both sides count), or None; Moller-Trumbore on all faces.

    Parameters
    ----------
    vertices : (n, 3) float array
    faces : (m, 3) int array
    origin, direction : the ray; the direction need not be unit length
    """
    origin = np.asarray(origin, dtype=np.float64)
    direction = np.asarray(direction, dtype=np.float64)
    norm = np.linalg.norm(direction)
    if not (np.isfinite(origin).all() and np.isfinite(direction).all()) or norm == 0:
        return None
    direction = direction / norm
    v0, v1, v2 = (vertices[faces[:, i]] for i in range(3))
    edge1, edge2 = v1 - v0, v2 - v0
    p = np.cross(direction, edge2)
    det = np.einsum("ij,ij->i", edge1, p)
    # Degenerate faces and faces edge-on to the ray have det ~ 0; they cannot be hit.
    usable = np.abs(det) > 1e-12
    inv = np.divide(1.0, det, out=np.zeros_like(det), where=usable)
    s = origin - v0
    u = np.einsum("ij,ij->i", s, p) * inv
    q = np.cross(s, edge1)
    v = (q @ direction) * inv
    t = np.einsum("ij,ij->i", edge2, q) * inv
    hit = usable & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 0)
    if not hit.any():
        return None
    candidates = np.flatnonzero(hit)
    face = int(candidates[np.argmin(t[candidates])])
    return Hit(face, origin + t[face] * direction, float(t[face]))


def face_centroids(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(m, 3) centroid of every face."""
    return vertices[faces].mean(axis=1)


def brush_faces(vertices: np.ndarray, faces: np.ndarray, center: Sequence[float],
                radius: float) -> np.ndarray:
    """Ids of the faces whose centroid is within ``radius`` of ``center``.

    This is the scribble node's own rule for spheres, so a brush dab selects
    what a sphere of the same size in the graph file would.
    """
    offsets = face_centroids(vertices, faces) - np.asarray(center, dtype=np.float64)
    return np.flatnonzero(np.einsum("ij,ij->i", offsets, offsets) <= radius * radius)


def painted(mask: np.ndarray, brushed: np.ndarray, erase: bool) -> np.ndarray:
    """A scribble mask with the brushed face ids added (or removed when ``erase``)."""
    result = np.asarray(mask, dtype=bool).copy()
    result[brushed] = not erase
    return result


def scribble_changes(params: dict[str, Any], mask: np.ndarray) -> dict[str, Any]:
    """The parameter values that make a scribble node mark exactly ``mask``.

    The mask becomes the ``faces`` list; vertex ids, spheres, strokes and
    ``all`` are cleared when set, because erasing must be able to remove
    faces that a sphere marked. Only parameters that change are returned.
    """
    wanted: dict[str, Any] = {"faces": [int(i) for i in np.flatnonzero(mask)]}
    for name, empty in (("vertices", []), ("spheres", []), ("strokes", []), ("all", False)):
        if params.get(name):
            wanted[name] = empty
    return {name: value for name, value in wanted.items() if params.get(name) != value}


# -- colouring ----------------------------------------------------------------------------

def layer_labels(n_faces: int, masks: Sequence[np.ndarray]) -> np.ndarray:
    """A layer index per face, -1 where no mask marks it; later layers win overlaps,
    as later layers are blended over earlier ones."""
    labels = np.full(n_faces, -1, dtype=np.int64)
    for index, mask in enumerate(masks):
        labels[np.asarray(mask, dtype=bool)] = index
    return labels


def weight_labels(weights: np.ndarray, bins: int = WEIGHT_BINS) -> np.ndarray:
    """Weights in [0, 1] quantized to ``bins`` labels 0..bins-1 (the view colours by label)."""
    clipped = np.clip(np.nan_to_num(np.asarray(weights, dtype=np.float64)), 0.0, 1.0)
    return np.minimum((clipped * bins).astype(np.int64), bins - 1)


def weight_colour(label: int, bins: int = WEIGHT_BINS) -> tuple[int, int, int]:
    """Blue (weight 0) to red (weight 1), the colours of the render nodes' heat maps."""
    x = (label + 0.5) / bins
    return int(255 * x), int(80 * (1 - abs(2 * x - 1))), int(255 * (1 - x))


def face_groups(labels: np.ndarray) -> dict[int, np.ndarray]:
    """Face ids per label. viser's meshes take one colour each, so a coloured
    mesh is drawn as one sub-mesh per label over the same vertices."""
    return {int(label): np.flatnonzero(labels == label) for label in np.unique(labels)}


# -- the graph ----------------------------------------------------------------------------

def scribble_nodes(graph: Graph) -> list[str]:
    """The graph's scribble nodes, in file order: the layers the studio edits."""
    return [node_id for node_id, spec in graph.nodes.items() if spec.type == SCRIBBLE_TYPE]


def output_refs_of_type(graph: Graph, node_id: str, type_name: str) -> list[str]:
    """``"node.port"`` for every output of that node with the named port type."""
    node_type = registry.get(graph.nodes[node_id].type)
    return [f"{node_id}.{port}" for port, out in node_type.outputs.items()
            if out.type.name == type_name]


def downstream_ref(graph: Graph, node_id: str, type_name: str) -> str | None:
    """The first output of the named type downstream of a node, in file order
    (a scribble's selection or blending weights), or None."""
    below = nx.descendants(graph.dag, node_id)
    for other in graph.nodes:
        if other in below:
            refs = output_refs_of_type(graph, other, type_name)
            if refs:
                return refs[0]
    return None


def result_ref(graph: Graph) -> str:
    """The result animation: the last Animation output with no Animation downstream.

    Raises
    ------
    GraphError
        the graph makes no animation.
    """
    dag = graph.dag
    for node_id in reversed(list(graph.nodes)):
        refs = output_refs_of_type(graph, node_id, "Animation")
        if refs and not any(output_refs_of_type(graph, d, "Animation")
                            for d in nx.descendants(dag, node_id)):
            return refs[0]
    raise GraphError([Problem("(graph)", "it makes no animation for the studio to play")])


def inside_folder(folder: Path, name: str) -> Path:
    """``name`` as a ``.json`` path inside ``folder``.

    Raises
    ------
    ValueError
        the name leaves the folder (``..``, an absolute path, a symlink out) or
        does not end in ``.json``.
    """
    root = folder.resolve()
    path = (root / name).resolve()
    if path.parent != root and root not in path.parents:
        raise ValueError(f"{name!r} is outside the graph's folder {root}")
    if path.suffix != ".json":
        raise ValueError(f"{name!r}: a graph file name must end in .json")
    return path


@dataclass(frozen=True)
class NodeTiming:
    """One node that a run computed, and how long it took."""

    node_id: str
    seconds: float


def computed_nodes(result: RunResult) -> list[NodeTiming]:
    """The nodes a run computed (not those it found cached), in run order."""
    return [NodeTiming(node_id, state.seconds) for node_id, state in result.states.items()
            if state.status == "computed"]


def describe_run(result: RunResult, seconds: float) -> str:
    """Markdown telling what a run recomputed, how long each took, and what failed."""
    timings = computed_nodes(result)
    cached = sum(state.status == "cached" for state in result.states.values())
    lines = [f"**{len(timings)} recomputed, {cached} cached, {seconds:.2f} s**", ""]
    lines += [f"- `{t.node_id}` {t.seconds * 1000:.0f} ms" for t in timings]
    lines += [f"- failed: {failure}" for failure in result.failures]
    return "\n".join(lines)


# -- the model ----------------------------------------------------------------------------

@dataclass(frozen=True)
class Edit:
    """What one brush dab did: the faces it covered, the parameters it set, the run after."""

    node_id: str
    faces: np.ndarray
    changes: dict[str, Any]
    result: RunResult | None
    seconds: float


class StudioModel:
    """The studio's state without a browser: a session, its layers and the last run.

    Every method holds one lock, because viser calls back from a thread pool
    and the session is not meant for concurrent runs.

    Parameters
    ----------
    session : the session over the graph; the graph's ``base_dir`` is the
        only folder the studio writes to.

    Raises
    ------
    GraphError
        the graph has no scribble node or makes no animation.
    """

    def __init__(self, session: Session) -> None:
        self.session = session
        self.graph = session.graph
        self.layers = scribble_nodes(self.graph)
        if not self.layers:
            raise GraphError([Problem("(graph)", "it has no scribble node for the studio to edit")])
        self.result_ref = result_ref(self.graph)
        self.mesh_ref = self.graph.nodes[self.layers[0]].inputs["mesh"]
        self.overlay_refs = {
            layer: {"selection": downstream_ref(self.graph, layer, "Selection"),
                    "weights": downstream_ref(self.graph, layer, "Weights")}
            for layer in self.layers}
        self.lock = threading.RLock()
        self.last: RunResult | None = None
        self.last_seconds = 0.0

    def targets(self) -> list[str]:
        """The nodes the studio shows: the result, the target mesh, layers and overlays.
        Save and picture nodes are left out, so that an edit writes no file."""
        refs = [self.result_ref, self.mesh_ref, *self.layers]
        refs += [ref for overlays in self.overlay_refs.values() for ref in overlays.values() if ref]
        return list(dict.fromkeys(OutputRef.parse(ref).node for ref in refs))

    def run(self) -> RunResult:
        """Run what the studio shows; only what changed since the last run recomputes."""
        with self.lock:
            start = time.perf_counter()
            self.last = self.session.run(self.targets())
            self.last_seconds = time.perf_counter() - start
            return self.last

    def value(self, ref: str) -> Any:
        """A value of the last run (running first if there was none)."""
        with self.lock:
            return (self.last or self.run())[ref]

    def target_mesh(self) -> Any:
        """The mesh the scribbles are drawn on (``vertices``, ``faces``)."""
        return self.value(self.mesh_ref)

    def animation(self) -> Any:
        """The result animation (``frames``, ``fps``)."""
        return self.value(self.result_ref)

    def labels(self, overlay: str, layer: str) -> np.ndarray:
        """A label per target face for an overlay (see :data:`OVERLAYS`); -1 is uncoloured.

        Raises
        ------
        ValueError
            an unknown overlay or layer.
        """
        if layer not in self.layers or overlay not in OVERLAYS:
            raise ValueError(f"no overlay {overlay!r} of layer {layer!r}")
        n_faces = len(self.target_mesh().faces)
        if overlay == "scribbles":
            return layer_labels(n_faces, [self.value(node) for node in self.layers])
        ref = self.overlay_refs[layer][overlay]
        if ref is None:
            return np.full(n_faces, -1, dtype=np.int64)
        if overlay == "selection":
            return np.where(np.asarray(self.value(ref), dtype=bool), self.layers.index(layer), -1)
        return weight_labels(self.value(ref))

    def paint(self, layer: str, origin: Sequence[float], direction: Sequence[float],
              radius: float, erase: bool = False) -> Edit | None:
        """Paint (or erase) the faces within ``radius`` of where the ray hits the target,
        set the layer's scribble node and re-run; None when the ray misses.

        Raises
        ------
        ValueError
            an unknown layer or a radius that is not a positive number.
        """
        if layer not in self.layers:
            raise ValueError(f"no scribble node {layer!r}; the layers are {self.layers}")
        if not (isinstance(radius, (int, float)) and np.isfinite(radius) and radius > 0):
            raise ValueError(f"brush radius must be a positive number, got {radius!r}")
        with self.lock:
            mesh = self.target_mesh()
            hit = pick_face(mesh.vertices, mesh.faces, origin, direction)
            if hit is None:
                return None
            brushed = brush_faces(mesh.vertices, mesh.faces, hit.point, radius)
            brushed = np.union1d(brushed, [hit.face])  # a small brush still marks the face hit
            mask = painted(self.value(layer), brushed, erase)
            changes = scribble_changes(self.graph.nodes[layer].params, mask)
            if not changes:
                return Edit(layer, brushed, changes, None, 0.0)
            for name, value in changes.items():
                self.session.set(layer, name, value)
            result = self.run()
            return Edit(layer, brushed, changes, result, self.last_seconds)

    def save(self, name: str) -> Path:
        """Write the graph, edits included, as ``name`` inside the graph's folder.

        Raises
        ------
        ValueError
            the name is outside the folder or not a ``.json`` name.
        """
        path = inside_folder(Path(self.graph.base_dir), name)
        with self.lock:
            save_graph(self.graph, path)
        return path


# -- the web app --------------------------------------------------------------------------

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
        self.target_handles: list[Any] = []
        self.result_handle: Any = None
        self.frame = 0
        self.stopped = threading.Event()
        mesh = model.target_mesh()
        diagonal = float(np.linalg.norm(np.ptp(mesh.vertices, axis=0))) or 1.0
        self.result_offset = np.array([1.2 * float(np.ptp(mesh.vertices[:, 0])) + 0.1 * diagonal,
                                       0.0, 0.0])
        self._build_gui(diagonal, graph_name)
        self._frame_camera(mesh.vertices, diagonal)
        self.server.scene.on_click()(self._guarded(self._on_click))
        self.refresh()
        self.player = threading.Thread(target=self._play, name="studio-player", daemon=True)
        self.player.start()

    def _build_gui(self, diagonal: float, graph_name: str) -> None:
        gui = self.server.gui
        gui.add_markdown("**animsynth studio**: click the left mesh to paint the chosen layer")
        self.layer = gui.add_dropdown("layer", self.model.layers, initial_value=self.model.layers[0])
        self.mode = gui.add_dropdown("brush", ["paint", "erase"], initial_value="paint")
        self.radius = gui.add_slider("brush radius", min=round(0.005 * diagonal, 4),
                                     max=round(0.3 * diagonal, 4), step=round(0.005 * diagonal, 4),
                                     initial_value=round(0.05 * diagonal, 4))
        self.overlay = gui.add_dropdown("overlay", list(OVERLAYS), initial_value=OVERLAYS[0])
        frames = self.model.animation().frames
        self.frame_slider = gui.add_slider("frame", min=0, max=max(len(frames) - 1, 1), step=1,
                                           initial_value=0)
        self.playing = gui.add_checkbox("play", True)
        self.save_name = gui.add_text("save as", graph_name)
        save = gui.add_button("save graph")
        self.status = gui.add_markdown("")
        self.run_report = gui.add_markdown("")
        self.layer.on_update(self._guarded(lambda _: self.show_target()))
        self.overlay.on_update(self._guarded(lambda _: self.show_target()))
        self.frame_slider.on_update(self._guarded(lambda _: self.show_frame(int(self.frame_slider.value))))
        save.on_click(self._guarded(lambda _: self._save()))

    def _frame_camera(self, vertices: np.ndarray, diagonal: float) -> None:
        # The creatures and most scanned meshes are y-up; look at the target and result pair.
        self.server.scene.set_up_direction("+y")
        centre = vertices.mean(axis=0) + self.result_offset / 2
        camera = self.server.initial_camera
        camera.look_at = tuple(centre)
        camera.position = tuple(centre + np.array([0.0, 0.25, 1.0]) * (diagonal + self.result_offset[0]))

    def _guarded(self, callback: Callable[[Any], None]) -> Callable[[Any], None]:
        """The callback, with any error shown in the status line instead of ending the server."""
        def guarded(event: Any) -> None:
            try:
                callback(event)
            except (ValueError, GraphError) as error:
                self.status.content = f"rejected: {error}"
            except Exception:  # a bug: keep serving, but say so and keep the traceback
                traceback.print_exc()
                self.status.content = "internal error (traceback on the server's console)"
        return guarded

    def refresh(self) -> None:
        """Redraw everything that depends on node values: target colours, result, report."""
        with self.model.lock:
            self.show_target()
            self.show_frame(self.frame)
            if self.model.last is not None:
                self.run_report.content = describe_run(self.model.last, self.model.last_seconds)

    def show_target(self) -> None:
        """Draw the target mesh, one sub-mesh per overlay label."""
        mesh = self.model.target_mesh()
        overlay = str(self.overlay.value)
        labels = self.model.labels(overlay, str(self.layer.value))
        handles = []
        for label, ids in face_groups(labels).items():
            if label < 0:
                colour = BASE_COLOUR
            elif overlay == "weights":
                colour = weight_colour(label)
            else:
                colour = PALETTE[label % len(PALETTE)]
            handles.append(self.server.scene.add_mesh_simple(
                f"/target/{label + 1}", mesh.vertices, mesh.faces[ids], color=colour,
                side="double"))
        for old in self.target_handles:
            if old.name not in {h.name for h in handles}:
                old.remove()
        self.target_handles = handles

    def show_frame(self, frame: int) -> None:
        """Show one frame of the result animation, beside the target."""
        animation = self.model.animation()
        self.frame = frame % len(animation.frames)
        vertices = animation.frames[self.frame].astype(np.float32)
        if self.result_handle is None:
            self.result_handle = self.server.scene.add_mesh_simple(
                "/result", vertices, animation.reference.faces, color=(230, 200, 150),
                side="double", position=tuple(self.result_offset))
        else:
            # Only the positions change from frame to frame: send those alone.
            self.result_handle.vertices = vertices

    def _on_click(self, event: Any) -> None:
        edit = self.model.paint(str(self.layer.value), event.ray_origin, event.ray_direction,
                                float(self.radius.value), erase=self.mode.value == "erase")
        if edit is None:
            self.status.content = "the click missed the target"
            return
        self.refresh()
        # The status is set last, so that a reader who sees it sees the redrawn scene too.
        action = "erased" if self.mode.value == "erase" else "painted"
        self.status.content = f"{action} {len(edit.faces)} faces of `{edit.node_id}`"

    def _save(self) -> None:
        path = self.model.save(str(self.save_name.value))
        self.status.content = f"saved {path.name}"

    def _play(self) -> None:
        """Advance the frame while "play" is ticked, at the animation's frame rate."""
        while not self.stopped.is_set():
            animation = self.model.animation()
            fps = float(getattr(animation, "fps", 24.0)) or 24.0
            if self.playing.value:
                try:
                    with self.model.lock:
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
