"""The studio's state without a browser: :class:`StudioModel` over one session.

Every edit changes the graph (one node's parameters where it can: a
scribble, a layer's timing, a markers node; a few nodes for a new layer, a
removed one or a committed pose), re-runs what the studio shows, and
returns an :class:`Edit` with the run. The session's caches make the run
recompute only what is downstream of the change. An edit whose run fails
is undone, and the failure raised as a ValueError; the graph never stays
broken. Every edit that ran joins the :class:`~.history.History`:
:meth:`StudioModel.undo` and :meth:`StudioModel.redo` put the graph's
nodes back as they were, so the session's caches answer them.

A graph without layers (a plain transfer such as graphs/horse-camel.json)
opens too: the target is the mesh the result's transfer solves on, and
:meth:`StudioModel.add_layer` lays the first layer over the transfer's
gradients.

Pose edits are previewed through *transient* nodes (ids starting with
``studio_``): a scribble of the picked stiff part, its selection and
blending weights, a ``pose`` node, and a ``transfer`` of the frame on
screen alone, which reuses the result's factorization. They are left out
of what is saved; committing a pose renames them into the graph and wires
the rotations into the result's transfer.
"""

from __future__ import annotations

import copy
import functools
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from animsynth.apps.studio.history import History, Step, copied
from animsynth.apps.studio.layers import (
    LAYER_SUFFIXES,
    LAYER_TYPES,
    LayerChain,
    input_ref,
    inserted_before,
    layer_chain,
    node_of,
    output_refs_of_type,
    private_nodes,
    readers,
    renamed,
    result_ref,
    rewired,
    scribble_nodes,
    target_mesh_ref,
    unused_name,
    warp_between,
)
from animsynth.apps.studio.overlays import (
    OVERLAYS,
    Legend,
    heat_labels,
    heat_top,
    layer_colours,
    layer_labels,
    part_labels,
    relative,
)
from animsynth.graph import registry
from animsynth.graph.errors import GraphError
from animsynth.graph.fileformat import save_graph
from animsynth.graph.model import Graph, NodeSpec
from animsynth.graph.node import CachePolicy
from animsynth.graph.validate import graph_problems
from animsynth.nodes.kernels.camera import Camera
from animsynth.nodes.kernels.layering import layer_times
from animsynth.nodes.kernels.markers import marker_proposals, warped_partners
from animsynth.nodes.kernels.mesh import bounding_box_diagonal, point_tree
from animsynth.nodes.kernels.picking import rectangle_faces, stroke_faces
from animsynth.nodes.recipes import (
    BLEND_WEIGHTS_TYPE,
    CREATURE_MARKERS_TYPE,
    CREATURE_TYPE,
    LOAD_MARKERS_TYPE,
    POSE_TYPE,
    SAVE_ANIMATION_TYPE,
    SCRIBBLE_TYPE,
    SELECT_TYPE,
    TRANSFER_TYPE,
    layer_specs,
)
from animsynth.runtime.events import Status
from animsynth.runtime.session import RunResult, Session

TRANSIENT_PREFIX = "studio_"
# The pose preview's nodes, by role; committing keeps all but the frame.
POSE_ROLES = ("part", "selection", "weights", "rotations", "frame")
EXPORT_SUFFIXES = (".glb", ".npz", ".pc2")
# The largest brush radius, of the target's bounding box diagonal: a dab that size
# already takes most of a creature.
MAX_BRUSH = 0.3
# How far from a rotation a view matrix may be (the pose node's own tolerance).
ROTATION_TOLERANCE = 1e-6
# How many marker pairs the studio proposes at a time: a few to choose from; each one
# accepted makes the proposals again around it.
PROPOSALS = 8


def kept_nodes(nodes: dict[str, NodeSpec]) -> dict[str, NodeSpec]:
    """The nodes without the pose preview's (ids starting with ``studio_``): what is
    saved, and what the history keeps."""
    return {k: s for k, s in nodes.items() if not k.startswith(TRANSIENT_PREFIX)}


def painted(mask: np.ndarray, brushed: np.ndarray, erase: bool) -> np.ndarray:
    """A scribble mask with the brushed face ids added (or removed when ``erase``).

    Parameters
    ----------
    mask : (m,) bool array, the scribble
    brushed : (k,) int array of face ids
    erase : bool

    Returns
    -------
    (m,) bool array, a new one
    """
    result = np.asarray(mask, dtype=bool).copy()
    result[brushed] = not erase
    return result


def scribble_changes(params: dict[str, Any], mask: np.ndarray) -> dict[str, Any]:
    """The parameter values that make a scribble node mark exactly ``mask``.

    The mask becomes the ``faces`` list; the scribble type's other marks
    (vertex ids, spheres, strokes, ``all``) go back to their defaults when
    set, because erasing must be able to remove faces that a sphere marked.
    Only parameters that change are returned.
    """
    declared = registry.get(SCRIBBLE_TYPE).params
    wanted: dict[str, Any] = {name: copy.deepcopy(param.default)
                              for name, param in declared.items() if params.get(name)}
    wanted["faces"] = [int(i) for i in np.flatnonzero(mask)]
    return {name: value for name, value in wanted.items() if params.get(name) != value}


def symmetry_plane(vertices: np.ndarray) -> tuple[int, float]:
    """The plane a mesh is most nearly the mirror image of itself across: of the three
    planes through its bounding box's centre normal to an axis, the one across which
    its vertices' mirror images lie nearest its vertices (on average).

    Parameters
    ----------
    vertices : (n, 3) float array

    Returns
    -------
    (axis, position): the plane is where coordinate ``axis`` (0, 1, 2) is ``position``
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    middle = (vertices.min(axis=0) + vertices.max(axis=0)) / 2
    tree = point_tree(vertices)
    errors = []
    for axis in range(3):
        mirrored = vertices.copy()
        mirrored[:, axis] = 2 * middle[axis] - mirrored[:, axis]
        errors.append(float(tree.query(mirrored)[0].mean()))
    axis = int(np.argmin(errors))
    return axis, float(middle[axis])


def mirrored_rays(rays: Sequence[tuple[Sequence[float], Sequence[float]]],
                  plane: tuple[int, float]) -> list[tuple[np.ndarray, np.ndarray]]:
    """Rays mirrored across a plane (:func:`symmetry_plane`): on a symmetric mesh each
    meets the mirror image of the point its ray meets."""
    axis, position = plane
    mirrored = []
    for origin, direction in rays:
        origin, direction = np.array(origin, dtype=np.float64), np.array(direction, dtype=np.float64)
        origin[axis], direction[axis] = 2 * position - origin[axis], -direction[axis]
        mirrored.append((origin, direction))
    return mirrored


def brushed_faces(vertices: np.ndarray, faces: np.ndarray,
                  rays: Sequence[tuple[Sequence[float], Sequence[float]]], radius: float,
                  mirror: tuple[int, float] | None = None) -> np.ndarray:
    """The faces a brush stroke covers (:func:`~animsynth.nodes.kernels.picking.stroke_faces`)
    and, given a ``mirror`` plane, those its mirror image covers.

    Returns
    -------
    (k,) int64 array, sorted face ids
    """
    covered = stroke_faces(vertices, faces, rays, radius)
    if mirror is None:
        return covered
    return np.union1d(covered, stroke_faces(vertices, faces, mirrored_rays(rays, mirror), radius))


def inside_folder(folder: Path, name: str, suffixes: Sequence[str] = (".json",)) -> Path:
    """``name`` as a path inside ``folder``, with one of the allowed suffixes.

    Raises
    ------
    ValueError
        the name leaves the folder (``..``, an absolute path, a symlink out) or
        has another suffix.
    """
    root = folder.resolve()
    path = (root / str(name)).resolve()
    if path.parent != root and root not in path.parents:
        raise ValueError(f"{name!r} is outside the graph's folder {root}")
    if path.suffix not in suffixes:
        raise ValueError(f"{name!r}: the file name must end in {' or '.join(suffixes)}")
    return path


@dataclass(frozen=True)
class NodeTiming:
    """One node that a run computed, and how long it took."""

    node_id: str
    seconds: float


def computed_nodes(result: RunResult) -> list[NodeTiming]:
    """The nodes a run computed (not those it found cached), in run order."""
    return [NodeTiming(node_id, state.seconds) for node_id, state in result.states.items()
            if state.status == Status.COMPUTED]


def describe_run(result: RunResult, seconds: float) -> str:
    """Markdown telling what a run recomputed, how long each took, what failed, and the
    nodes' warnings (an empty selection says why)."""
    timings = computed_nodes(result)
    cached = sum(state.status == Status.CACHED for state in result.states.values())
    lines = [f"**{len(timings)} recomputed, {cached} cached, {seconds:.2f} s**", ""]
    lines += [f"- `{t.node_id}` {t.seconds * 1000:.0f} ms" for t in timings]
    if not timings:
        lines.append("- nothing recomputed: every value came from the cache")
    lines += [f"- failed: {failure}" for failure in result.failures]
    lines += [f"- warning: `{node_id}`: {warning}" for node_id, state in result.states.items()
              for warning in state.warnings]
    return "\n".join(lines)


@dataclass(frozen=True)
class Edit:
    """What one edit did: its name, the node it is about, what it set, the run after it.

    ``name`` is how the history lists it (``paint 120 faces of legs_scribble``);
    ``result`` is None when nothing changed (and nothing ran); ``seconds`` is
    the whole edit's, from changing the graph to the run's values; ``faces``
    are the faces a brush stroke or a pose covered, empty for other edits;
    ``notes`` what a painter should know about the stroke's selection (the
    engine's warnings about it, or that it did not change).
    """

    name: str
    node_id: str
    changes: dict[str, Any]
    result: RunResult | None
    seconds: float
    faces: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    notes: tuple[str, ...] = ()


def describe_edit(edit: Edit) -> str:
    """Markdown about one edit: its name, then what its run did (:func:`describe_run`),
    or that it changed nothing and nothing ran."""
    if edit.result is None:
        return f"**{edit.name}**: nothing changed, so nothing ran"
    return f"**{edit.name}**\n\n{describe_run(edit.result, edit.seconds)}"


def selection_notes(before: np.ndarray | None, after: np.ndarray | None,
                    warnings: Sequence[str]) -> tuple[str, ...]:
    """What a painter should know about a stroke's layer selection: the select node's
    warnings (it selects nothing, and why), else whether the selection stayed as it was.

    Parameters
    ----------
    before, after : (m,) bool arrays, the layer's selection before and after the
        stroke; None when the layer has no selection
    warnings : the select node's warnings in the run after the stroke
    """
    if warnings:
        return tuple(warnings)
    if before is not None and after is not None and np.array_equal(before, after):
        return ("the selection did not change: a stiff part is selected when more than half "
                "of it is scribbled, and no part crossed that line",)
    return ()


def whole_number(value: Any, name: str, low: int, high: int) -> int:
    """``value`` as an int in [low, high).

    Raises
    ------
    ValueError
        not an integer (bools and floats with a fraction are refused) or out of range.
    """
    if isinstance(value, bool) or not isinstance(value, (int, np.integer, float)) or (
            isinstance(value, float) and not value.is_integer()):
        raise ValueError(f"{name} must be a whole number, got {value!r}")
    if not low <= int(value) < high:
        raise ValueError(f"{name} {int(value)} is out of range: {low} to {high - 1}")
    return int(value)


def finite_number(value: Any, name: str) -> float:
    """``value`` as a finite float; ValueError otherwise."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)) \
            or not np.isfinite(value):
        raise ValueError(f"{name} must be a finite number, got {value!r}")
    return float(value)


def face_ids(faces: Any, n_faces: int) -> np.ndarray:
    """Face ids from the page, checked.

    Parameters
    ----------
    faces : anything array-like; a 1-D sequence of integers is accepted
    n_faces : int, the target's face count

    Returns
    -------
    (k,) int64 array, each in [0, n_faces)

    Raises
    ------
    ValueError
        not a 1-D sequence of integers, or an id out of range.
    """
    ids = np.asarray(faces)
    if ids.size == 0:
        return np.zeros(0, dtype=np.int64)
    if ids.ndim != 1 or not np.issubdtype(ids.dtype, np.integer):
        raise ValueError(f"faces must be a 1-D list of face ids, got shape {ids.shape} "
                         f"of {ids.dtype}")
    if ids.min() < 0 or ids.max() >= n_faces:
        raise ValueError(f"face ids must lie in 0..{n_faces - 1}")
    return ids.astype(np.int64)


def view_matrix(view_rotation: Any) -> np.ndarray:
    """A (3, 3) view-to-world rotation as the pose node takes it; ValueError otherwise."""
    view = np.asarray(view_rotation, dtype=np.float64)
    if view.shape != (3, 3) or not np.isfinite(view).all() \
            or np.abs(view.T @ view - np.eye(3)).max() > ROTATION_TOLERANCE \
            or abs(np.linalg.det(view) - 1.0) > ROTATION_TOLERANCE:
        raise ValueError("view_rotation must be a 3x3 rotation matrix (view-to-world)")
    return view


def locked(method: Callable[..., Any]) -> Callable[..., Any]:
    """A StudioModel method run holding the model's lock: viser calls back from a pool of
    threads, and an edit in one must not change the graph under a read in another."""
    @functools.wraps(method)
    def with_lock(self: StudioModel, *args: Any, **kwargs: Any) -> Any:
        with self.lock:
            return method(self, *args, **kwargs)
    return with_lock


class StudioModel:
    """The studio's state without a browser: a session, its layers and the last run.

    Every method holds one lock, because viser calls back from a thread pool
    and the session is not meant for concurrent runs: edits from several
    browser tabs run one after the other, each on the graph the one before left.

    Parameters
    ----------
    session : the session over the graph; the graph's ``base_dir`` is the
        only folder the studio writes to.

    Raises
    ------
    GraphError
        the graph makes no animation, or not by a transfer on a target mesh.
    """

    def __init__(self, session: Session) -> None:
        self.session = session
        self.graph = session.graph
        self.lock = threading.RLock()
        self.last: RunResult | None = None
        self.last_seconds = 0.0
        # The last pose preview's run and seconds, and the part it turned.
        self.last_preview: tuple[RunResult, float] | None = None
        self.pose_faces = np.zeros(0, dtype=np.int64)
        self.history = History()
        # The palette index each layer was given, gone layers included (see layer_colours).
        self.colours: dict[str, int] = {}
        self.symmetry: tuple[int, float] | None = None
        # Each layer's last marker proposals, with the content hashes of what they were
        # made from (see proposed_markers).
        self.proposals: dict[str, tuple[tuple[Any, ...], np.ndarray]] = {}
        self._read_structure()
        self.mesh_ref = target_mesh_ref(self.graph, self.result_ref)

    def _read_structure(self) -> None:
        """Find the layers (there may be none yet), their chains and the result again
        (after a structural edit)."""
        self.result_ref = result_ref(self.graph)
        self.layers = scribble_nodes(self.graph)
        self.colours.update(layer_colours(self.layers, self.colours))
        self.chains: dict[str, LayerChain] = {layer: layer_chain(self.graph, layer)
                                              for layer in self.layers}

    @property
    def result_node(self) -> str:
        """The id of the transfer node that makes the result animation."""
        return str(node_of(self.result_ref))

    # -- running ----------------------------------------------------------------------
    def targets(self) -> list[str]:
        """The nodes the studio shows: the result, the target mesh, and each layer's
        scribble, selection, weights, partition, source, indicator and markers. Save,
        picture and pose-preview nodes are left out, so that an edit writes no file."""
        refs = [self.result_ref, self.mesh_ref]
        for chain in self.chains.values():
            refs += [chain.scribble, chain.selection, chain.weights, chain.partition,
                     chain.source, chain.indicator, chain.markers]
        return list(dict.fromkeys(str(node_of(ref)) for ref in refs if ref))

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

    def _changed(self, apply: Callable[[], None], before: dict[str, NodeSpec]) -> RunResult:
        """Apply a change to the graph and run; put ``before`` back if the graph or the
        run fails.

        ``apply`` is a function of no arguments that changes ``self.graph``;
        ``before`` is a copy of the graph's nodes from before it.

        Raises
        ------
        ValueError
            the change made the graph invalid (the graph's message) or its run failed.
        """
        try:
            apply()
            problems = graph_problems(self.graph)
            if problems:
                raise GraphError(problems)
            self._read_structure()
            result = self.run()
            if result.failures:
                raise ValueError(f"the edit was undone: {result.failures[0]}")
        except (GraphError, ValueError) as error:
            self.graph.nodes = before
            self._read_structure()
            self.run()
            # One kind of rejection for callers: the graph's own checks are bad input too.
            raise ValueError(str(error)) from error
        return result

    def _edit(self, name: str, node_id: str, apply: Callable[[], None],
              changes: dict[str, Any], faces: np.ndarray | None = None) -> Edit:
        """Apply a change (see :meth:`_changed`), run, and record it in the history
        under ``name``, so that it can be undone.

        Raises
        ------
        ValueError
            the change made the graph invalid or its run failed; the graph is as before.
        """
        start = time.perf_counter()
        before = copied(self.graph.nodes)
        result = self._changed(apply, before)
        self.history.record(Step(name, node_id, kept_nodes(before),
                                 kept_nodes(copied(self.graph.nodes))))
        faces = np.zeros(0, dtype=np.int64) if faces is None else faces
        return Edit(name, node_id, changes, result, time.perf_counter() - start, faces)

    def _restored(self, step: Step, nodes: dict[str, NodeSpec], name: str) -> Edit:
        """Put the graph's nodes back as a step left them and run (undo and redo): the
        parameters are those of a run the session made, so its caches answer."""
        start = time.perf_counter()
        self.discard_pose()  # a preview was made on the graph being replaced
        result = self._changed(lambda: setattr(self.graph, "nodes", copied(nodes)),
                               copied(self.graph.nodes))
        return Edit(name, step.node_id, {"restored": step.name}, result,
                    time.perf_counter() - start)

    def undo(self) -> Edit | None:
        """Take the last edit back: the graph's nodes as they were before it, and a run
        that the caches answer. None when there is nothing to undo.

        Raises
        ------
        ValueError
            the graph before it no longer runs (a file it read went); nothing is undone.
        """
        with self.lock:
            step = self.history.undo()
            if step is None:
                return None
            try:
                return self._restored(step, step.before, f"undo {step.name}")
            except ValueError:
                self.history.redo()
                raise

    def redo(self) -> Edit | None:
        """Make the last undone edit again (see :meth:`undo`); None when there is none."""
        with self.lock:
            step = self.history.redo()
            if step is None:
                return None
            try:
                return self._restored(step, step.after, f"redo {step.name}")
            except ValueError:
                self.history.undo()
                raise

    # -- what is shown ----------------------------------------------------------------
    def target_mesh(self) -> Any:
        """The mesh the scribbles are drawn on (``vertices``, ``faces``)."""
        return self.value(self.mesh_ref)

    def animation(self) -> Any:
        """The result animation (``frames``, ``fps``, ``reference``)."""
        return self.value(self.result_ref)

    @locked
    def chain(self, layer: str, *needs: str) -> LayerChain:
        """A layer's chain, checked to have the named parts.

        Raises
        ------
        ValueError
            an unknown layer, or one without a needed part.
        """
        if layer not in self.layers:
            raise ValueError(f"no layer {layer!r}; the layers are {self.layers}")
        chain = self.chains[layer]
        missing = [name for name in needs if getattr(chain, name) is None]
        if missing:
            raise ValueError(f"layer {layer!r} has no {', '.join(missing)} in this graph")
        return chain

    @locked
    def labels(self, overlay: str, layer: str) -> np.ndarray:
        """A label per target face for an overlay (see :data:`OVERLAYS`); -1 is uncoloured.

        Heat maps label weights as they are and flexibility relative to its
        maximum (:func:`~animsynth.apps.studio.overlays.relative`).

        Raises
        ------
        ValueError
            an unknown overlay or layer.
        """
        chain = self.chain(layer)
        if overlay not in OVERLAYS:
            raise ValueError(f"no overlay {overlay!r}; the overlays are {list(OVERLAYS)}")
        n_faces = len(self.target_mesh().faces)
        if overlay == "scribbles":
            return layer_labels(n_faces, [self.value(node) for node in self.layers],
                                [self.colours[node] for node in self.layers])
        ref = {"selection": chain.selection, "weights": chain.weights, "indicator": chain.partition,
               "partitions": chain.partition}.get(overlay)
        if ref is None:
            return np.full(n_faces, -1, dtype=np.int64)
        if overlay == "selection":
            return np.where(np.asarray(self.value(ref), dtype=bool), self.colours[layer], -1)
        if overlay == "weights":
            return heat_labels(self.value(ref))
        partition = self.value(ref)
        return heat_labels(relative(partition.flexibility)) if overlay == "indicator" \
            else part_labels(partition.parts)

    @locked
    def legend(self, overlay: str, layer: str) -> Legend | None:
        """What the colours of a heat map overlay (weights, indicator) stand for, as
        :meth:`labels` draws them; None for the other overlays, or without the values.

        Raises
        ------
        ValueError
            an unknown layer.
        """
        chain = self.chain(layer)
        if overlay == "weights" and chain.weights is not None:
            return Legend(f"{layer}: blending weight", 0.0, 1.0)
        if overlay == "indicator" and chain.partition is not None:
            top = heat_top(self.value(chain.partition).flexibility)
            return Legend(f"{layer}: target flexibility", 0.0, top, open_top=True)
        return None

    @locked
    def param(self, node_id: str, name: str) -> Any:
        """A node's parameter, its type's default when the graph does not set it."""
        spec = self.graph.nodes[node_id]
        return spec.params.get(name, registry.get(spec.type).params[name].default)

    @locked
    def layer_settings(self, layer: str) -> dict[str, Any]:
        """The layer node's mode (its type), start frame and speed."""
        node = self.chain(layer, "layer_node").layer_node
        return {"mode": self.graph.nodes[node].type, "start": self.param(node, "start"),
                "speed": self.param(node, "speed")}

    @locked
    def source_animation(self, layer: str) -> Any:
        """The animation a layer takes its motion from."""
        return self.value(self.chain(layer, "source").source)

    @locked
    def source_indicator(self, layer: str) -> np.ndarray | None:
        """The flexibility of the layer's source faces (where markers matter), or None."""
        chain = self.chain(layer)
        return None if chain.indicator is None else self.value(chain.indicator)

    @locked
    def source_frame(self, layer: str, frame: int) -> int:
        """The source frame the layer plays at the result's ``frame`` (>= 0): the layer
        node's own timing (:func:`~animsynth.nodes.kernels.layering.layer_times`), rounded
        down."""
        node = self.chain(layer, "layer_node").layer_node
        _, shown, _, _ = layer_times(frame + 1, self.source_animation(layer).n_frames,
                                     self.param(node, "start"), self.param(node, "speed"),
                                     self.param(node, "wrap"))
        return int(shown[frame])

    @locked
    def markers(self, layer: str) -> np.ndarray:
        """(p, 2) int array, the layer's (source vertex, target vertex) pairs."""
        return np.asarray(self.value(self.chain(layer, "markers").markers), dtype=np.int64)

    @locked
    def source_candidates(self) -> list[str]:
        """Nodes a new layer can take its source from: those giving an animation and its
        mesh (the graph's loaders and creatures)."""
        return [node_id for node_id in self.graph.nodes
                if not node_id.startswith(TRANSIENT_PREFIX)
                and output_refs_of_type(self.graph, node_id, "Animation")
                and output_refs_of_type(self.graph, node_id, "Mesh")]

    @locked
    def warped_sources(self) -> list[str]:
        """The source candidates that a warp of the graph already fits onto the target
        (a plain transfer's source): a layer of one of them is ready to paint."""
        return [node_id for node_id in self.source_candidates()
                if warp_between(self.graph, output_refs_of_type(self.graph, node_id, "Mesh")[0],
                                self.mesh_ref) is not None]

    # -- scribbles ----------------------------------------------------------------------
    def paint_faces(self, layer: str, faces: np.ndarray, erase: bool = False) -> Edit:
        """Add face ids to a layer's scribble (or remove them) and re-run.

        This is the brush stroke once the pointer input became faces; the
        other painting methods build on it.

        Parameters
        ----------
        layer : a scribble node id, one of :attr:`layers`
        faces : (k,) int array of target face ids
        erase : remove the faces instead of adding them

        Returns
        -------
        Edit, with ``result`` None when the scribble already was so, and
        ``notes`` on the layer's selection (see :func:`selection_notes`).

        Raises
        ------
        ValueError
            an unknown layer, or face ids that are not ids of the target's faces.
        """
        with self.lock:
            selection = self.chain(layer).selection
            ids = face_ids(faces, len(self.target_mesh().faces))
            mask = painted(self.value(layer), ids, erase)
            changes = scribble_changes(self.graph.nodes[layer].params, mask)
            name = f"{'erase' if erase else 'paint'} {len(ids)} faces of {layer}"
            if not changes:
                return Edit(name, layer, changes, None, 0.0, ids)
            before = None if selection is None else self.value(selection)

            def apply() -> None:
                for param, value in changes.items():
                    self.session.set(layer, param, value)

            edit = self._edit(name, layer, apply, changes, ids)
            if selection is None:
                return edit
            return replace(edit, notes=selection_notes(
                before, self.value(selection), edit.result.states[node_of(selection)].warnings))

    def paint_stroke(self, layer: str, rays: Sequence[tuple[Sequence[float], Sequence[float]]],
                     radius: float, erase: bool = False, mirror: bool = False) -> Edit | None:
        """Paint (or erase) a brush stroke: a dab of ``radius`` where each ray hits the
        target, and with ``mirror`` the same across the target's symmetry plane
        (:meth:`mirror_plane`); None when every ray misses.

        Raises
        ------
        ValueError
            an unknown layer, or a radius that is not a positive number at most
            :data:`MAX_BRUSH` of the target's diagonal.
        """
        self.chain(layer)
        largest = MAX_BRUSH * bounding_box_diagonal(self.target_mesh().vertices)
        if not 0 < finite_number(radius, "brush radius") <= largest:
            raise ValueError(f"brush radius must be positive and at most {largest:.3g} (of "
                             f"the target's size), got {radius!r}")
        with self.lock:
            mesh = self.target_mesh()
            faces = brushed_faces(mesh.vertices, mesh.faces, rays, float(radius),
                                  self.mirror_plane() if mirror else None)
            return self.paint_faces(layer, faces, erase) if len(faces) else None

    def mirror_plane(self) -> tuple[int, float]:
        """The target's symmetry plane (:func:`symmetry_plane`), which mirrored strokes
        are mirrored across; found once, as the studio never changes the target's mesh."""
        with self.lock:
            if self.symmetry is None:
                self.symmetry = symmetry_plane(self.target_mesh().vertices)
            return self.symmetry

    def paint(self, layer: str, origin: Sequence[float], direction: Sequence[float],
              radius: float, erase: bool = False) -> Edit | None:
        """One brush dab where a ray hits the target (see :meth:`paint_stroke`)."""
        return self.paint_stroke(layer, [(origin, direction)], radius, erase)

    def paint_rectangle(self, layer: str, camera: Camera, corner_a: Sequence[float],
                        corner_b: Sequence[float], erase: bool = False) -> Edit | None:
        """Paint (or erase) the faces a screen rectangle selects, its corners in the
        camera's pixels (:func:`~animsynth.nodes.kernels.picking.rectangle_faces`); None
        when it takes none."""
        with self.lock:
            mesh = self.target_mesh()
            faces = rectangle_faces(mesh.vertices, mesh.faces, camera, corner_a, corner_b)
            return self.paint_faces(layer, faces, erase) if len(faces) else None

    # -- layers -----------------------------------------------------------------------
    def add_layer(self, source: str | dict[str, Any], mode: str = LAYER_TYPES[0],
                  faces: Sequence[int] = (), name: str | None = None) -> Edit:
        """Lay a new source animation over the stack, where ``faces`` are scribbled.

        The paper's whole chain is added (gradients, indicator, markers, warp,
        correspondence, mapped gradients, partition, scribble, selection,
        blending system and weights, and the blend or compound node) and the
        new layer node becomes the result transfer's gradients, over what it
        read before.

        Parameters
        ----------
        source : the id of a node giving an animation and its mesh (a loader or
            a creature, :meth:`source_candidates`), or the parameters of a new
            creature node (e.g. ``{"kind": "bird", "motion": "flap"}``)
        mode : "blend" or "compound"
        faces : the new scribble's target faces
        name : the layer node's id; by default ``layer``, ``layer2``...

        Markers come from the landmarks when source and target both have them
        (procedural creatures), else from a warp the graph already makes from
        the source onto the target (another layer's, or a plain transfer's),
        whose parameters the new warp takes, so that its values come from the cache.

        Raises
        ------
        ValueError
            an unknown source or mode, no way to find markers, bad faces, a taken name.
        """
        if mode not in LAYER_TYPES:
            raise ValueError(f"mode must be one of {list(LAYER_TYPES)}, got {mode!r}")
        with self.lock:
            ids = face_ids(list(faces), len(self.target_mesh().faces))
            name = name or unused_name(self.graph, "layer", LAYER_SUFFIXES)
            if name in self.graph.nodes or any(f"{name}_{s}" in self.graph.nodes
                                               for s in LAYER_SUFFIXES):
                raise ValueError(f"the name {name!r} is taken")
            new: list[NodeSpec] = []
            if isinstance(source, dict):
                new.append(NodeSpec(f"{name}_source", CREATURE_TYPE, params=dict(source)))
                source_id = f"{name}_source"
                graph = Graph(self.graph.base_dir)
                graph.nodes = {**self.graph.nodes, source_id: new[0]}
            elif source in self.source_candidates():
                source_id, graph = str(source), self.graph
            else:
                raise ValueError(f"no source {source!r}; choose one of {self.source_candidates()} "
                                 "or give a creature's parameters")
            animation = output_refs_of_type(graph, source_id, "Animation")[0]
            source_mesh = output_refs_of_type(graph, source_id, "Mesh")[0]
            markers, warp_params = self._new_markers(graph, name, source_id, source_mesh)
            base = input_ref(self.graph, self.result_node, "gradients")
            new += layer_specs(name, mode, animation, source_mesh, self.mesh_ref, markers, base,
                               scribble={"faces": [int(i) for i in ids]},
                               params={"warp": warp_params})

            def apply() -> None:
                self.graph.nodes = inserted_before(self.graph.nodes, self.result_node, new)
                self.graph.nodes[self.result_node].inputs["gradients"] = name

            return self._edit(f"add layer {name} ({mode} of {source_id})", name, apply,
                              {"added": [spec.id for spec in new]}, ids)

    def _new_markers(self, graph: Graph, name: str, source_id: str,
                     source_mesh: str) -> tuple[str | NodeSpec, dict[str, Any]]:
        """Markers for a new layer and its warp's parameters: from shared landmarks,
        else those of a warp from the source onto the target, with its parameters."""
        source_marks = output_refs_of_type(graph, source_id, "Landmarks")
        target_marks = output_refs_of_type(graph, str(node_of(self.mesh_ref)), "Landmarks")
        if source_marks and target_marks:
            return NodeSpec(f"{name}_markers", CREATURE_MARKERS_TYPE,
                            inputs={"source": source_marks[0], "target": target_marks[0]}), {}
        warp = warp_between(graph, source_mesh, self.mesh_ref)
        if warp is not None:
            return str(warp.inputs["markers"]), dict(warp.params)
        raise ValueError(f"no markers between {source_id!r} and the target: it has no "
                         "landmarks and no warp of the graph fits it onto the target")

    def remove_layer(self, layer: str) -> Edit:
        """Take a layer out: whatever read its layer node reads its base instead, and
        the nodes only it used go (its pictures too).

        Raises
        ------
        ValueError
            an unknown layer, or a layer without base that the transfer reads
            directly (nothing would be left to transfer).
        """
        with self.lock:
            node = self.chain(layer, "layer_node").layer_node
            base = input_ref(self.graph, node, "base")
            for reader, port in readers(self.graph, node):
                if base is None and not registry.get(self.graph.nodes[reader].type) \
                        .inputs[port].optional:
                    raise ValueError(f"layer {layer!r} has no base and {reader!r} needs its "
                                     "gradients; it cannot be removed")
            self.discard_pose()
            graph = Graph(self.graph.base_dir)
            graph.nodes = rewired(self.graph, node, base)
            gone = private_nodes(graph, node)

            def apply() -> None:
                self.graph.nodes = {k: s for k, s in graph.nodes.items() if k not in gone}

            return self._edit(f"remove layer {node}", node, apply, {"removed": sorted(gone)})

    def set_layer(self, layer: str, mode: str | None = None, start: int | None = None,
                  speed: float | None = None) -> Edit:
        """Change a layer's mode (blend or compound), start frame or speed.

        Raises
        ------
        ValueError
            an unknown layer or mode, a start or speed out of the node's range.
        """
        with self.lock:
            node = self.chain(layer, "layer_node").layer_node
            spec = self.graph.nodes[node]
            if mode is not None and mode not in LAYER_TYPES:
                raise ValueError(f"mode must be one of {list(LAYER_TYPES)}, got {mode!r}")
            changes: dict[str, Any] = {}
            if mode is not None and mode != spec.type:
                changes["mode"] = mode
            for param, value in (("start", start), ("speed", speed)):
                if value is not None and value != self.param(node, param):
                    changes[param] = value
            if not changes:
                return Edit(f"set {node}", node, changes, None, 0.0)
            name = f"set {node}: " + ", ".join(f"{k} {v}" for k, v in changes.items())

            def apply() -> None:
                if "mode" in changes:
                    self.graph.nodes[node] = NodeSpec(node, mode, spec.params, spec.inputs,
                                                      spec.cache)
                for param in ("start", "speed"):
                    if param in changes:
                        self.session.set(node, param, changes[param])

            return self._edit(name, node, apply, changes)

    # -- markers ----------------------------------------------------------------------
    def add_marker(self, layer: str, source_vertex: int, target_vertex: int) -> Edit:
        """Add a (source vertex, target vertex) pair to a layer's markers and re-run.

        Raises
        ------
        ValueError
            an unknown layer, vertex ids out of range.
        """
        with self.lock:
            chain = self.chain(layer, "markers", "source_mesh")
            n_source = len(self.value(chain.source_mesh).vertices)
            pair = [whole_number(source_vertex, "source vertex", 0, n_source),
                    whole_number(target_vertex, "target vertex", 0,
                                 len(self.target_mesh().vertices))]
            pairs = self.markers(layer).tolist()
            name = f"add marker pair {pair[0]}->{pair[1]} to {chain.markers_node}"
            if pair in pairs:
                return Edit(name, str(chain.markers_node), {}, None, 0.0)
            return self._set_markers(name, chain, pairs + [pair])

    def remove_marker(self, layer: str, index: int) -> Edit:
        """Remove the ``index``-th pair of a layer's markers and re-run.

        Raises
        ------
        ValueError
            an unknown layer, an index out of range, the last pair (the warp needs one).
        """
        with self.lock:
            chain = self.chain(layer, "markers", "source_mesh")
            pairs = self.markers(layer).tolist()
            index = whole_number(index, "marker index", 0, len(pairs))
            if len(pairs) == 1:
                raise ValueError("the last marker pair cannot be removed: the warp needs one")
            return self._set_markers(f"remove marker pair {index} of {chain.markers_node}",
                                     chain, pairs[:index] + pairs[index + 1:])

    @locked
    def proposed_markers(self, layer: str, count: int = PROPOSALS) -> np.ndarray:
        """Marker pairs the studio proposes for a layer, where they matter most first.

        The source vertices are :func:`~animsynth.nodes.kernels.markers.marker_proposals`
        of the layer's indicator, away from the markers it has; each target vertex is the
        one the layer's warp puts there
        (:func:`~animsynth.nodes.kernels.markers.warped_partners`). They are kept until
        the indicator, the markers or the warp change (by their content hashes), so
        redrawing costs nothing.

        Returns
        -------
        (q, 2) int64 array of (source vertex, target vertex) pairs, q <= ``count``:
        fewer when no other source vertex bends.

        Raises
        ------
        ValueError
            an unknown layer, one without an indicator, markers or warp, a bad count.
        """
        chain = self.chain(layer, "indicator", "markers", "source_mesh", "warp")
        source = self.value(chain.source_mesh)
        count = whole_number(count, "proposal count", 0, len(source.vertices) + 1)
        run = self.last or self.run()
        made_from = (count, *(tuple(sorted(run.states[str(node_of(ref))].hashes.items()))
                              for ref in (chain.indicator, chain.markers, chain.warp)))
        kept = self.proposals.get(layer)
        if kept is not None and kept[0] == made_from:
            return kept[1]
        source_ids = marker_proposals(source.vertices, source.faces,
                                      self.value(chain.indicator), self.markers(layer)[:, 0],
                                      count)
        warped_source, warped_target = (self.value(f"{chain.warp}.{port}")
                                        for port in ("source", "target"))
        pairs = np.column_stack([source_ids, warped_partners(
            warped_source.vertices, warped_source.faces, warped_target.vertices,
            warped_target.faces, source_ids)]).astype(np.int64)
        pairs.setflags(write=False)  # kept and handed out again: nobody may change it
        self.proposals[layer] = (made_from, pairs)
        return pairs

    def accept_proposal(self, layer: str, index: int) -> Edit:
        """Add the ``index``-th of a layer's proposed marker pairs (:meth:`proposed_markers`)
        to its markers, as :meth:`add_marker` does.

        Raises
        ------
        ValueError
            an unknown layer, one without proposals, an index out of range.
        """
        with self.lock:
            pairs = self.proposed_markers(layer)
            if not len(pairs):
                raise ValueError(f"layer {layer!r} has no marker proposals: nowhere else on "
                                 "its source bends")
            source_vertex, target_vertex = pairs[whole_number(index, "proposal", 0, len(pairs))]
            return self.add_marker(layer, int(source_vertex), int(target_vertex))

    def _set_markers(self, name: str, chain: LayerChain, pairs: list[list[int]]) -> Edit:
        """Make the layer's markers node a ``load_markers`` node with these inline pairs.

        A node of another type (``creature_markers``) is replaced in place, under
        the same id, so that what reads it still does and the graph saves as it runs.
        """
        node = str(chain.markers_node)
        spec = self.graph.nodes[node]
        loaded = spec.type == LOAD_MARKERS_TYPE
        inputs = dict(spec.inputs) if loaded else {
            "source": str(chain.source_mesh), "target": self.mesh_ref}
        params = {k: v for k, v in spec.params.items() if k != "path"} if loaded else {}
        params["pairs"] = pairs

        def apply() -> None:
            self.graph.nodes[node] = NodeSpec(node, LOAD_MARKERS_TYPE, params, inputs, spec.cache)

        return self._edit(name, node, apply, {"pairs": pairs})

    # -- pose ---------------------------------------------------------------------------
    def _pose_specs(self, chain: LayerChain, part_faces: np.ndarray, angle: float,
                    view: np.ndarray | None, frame: int) -> list[NodeSpec]:
        """The pose preview's nodes (see the module docstring)."""
        ids = {role: f"{TRANSIENT_PREFIX}pose_{role}" for role in POSE_ROLES}
        transfer = self.graph.nodes[self.result_node]
        pose_params: dict[str, Any] = {"axis": [0.0, 0.0, 1.0], "angle": angle}
        if view is not None:
            pose_params["view"] = view.tolist()
        pose_inputs = {"weights": ids["weights"]}
        if "rotations" in transfer.inputs:
            pose_inputs["rotations"] = transfer.inputs["rotations"]  # earlier edits first
        frame_params = {name: value for name, value in transfer.params.items() if name != "frames"}
        frame_params["frames"] = [frame]
        return [
            NodeSpec(ids["part"], SCRIBBLE_TYPE, {"faces": [int(f) for f in part_faces]},
                     {"mesh": self.mesh_ref}),
            NodeSpec(ids["selection"], SELECT_TYPE, inputs={"partition": str(chain.partition),
                                                            "scribble": ids["part"]}),
            NodeSpec(ids["weights"], BLEND_WEIGHTS_TYPE,
                     inputs={"system": str(chain.blend_system), "selection": ids["selection"]}),
            NodeSpec(ids["rotations"], POSE_TYPE, pose_params, pose_inputs),
            # Memory only: a preview frame is worth nothing on disk.
            NodeSpec(ids["frame"], TRANSFER_TYPE, frame_params,
                     {**{k: v for k, v in transfer.inputs.items() if k != "rotations"},
                      "rotations": ids["rotations"]}, cache=CachePolicy.NEVER_STORE.value),
        ]

    def preview_pose(self, layer: str, face: int, angle: float,
                     view_rotation: np.ndarray | None = None, frame: int = 0) -> np.ndarray:
        """Rotate the stiff part of a face and re-solve one frame, without changing the result.

        The part (of ``layer``'s partition) turns by ``angle`` about the view
        axis (the world's z axis when no view is given), the flexible faces
        around it by their blending weight (the pose node, Eq. 6's R), and
        the frame is solved by a one-frame transfer that reuses the result's
        factorization. Repeated calls for the same part recompute only the
        pose and the one-frame transfer.

        Parameters
        ----------
        layer : one of :attr:`layers`; its partition gives the parts
        face : int, a target face of the part to turn
        angle : float, degrees, counter-clockwise as the viewer sees it
        view_rotation : (3, 3) float array, optional; view-to-world, columns the
            view's right, up and towards-the-viewer axes (a camera's
            :func:`~animsynth.nodes.kernels.camera.camera_basis`, transposed)
        frame : int, the frame to solve

        Returns
        -------
        (n, 3) float64 array, the frame's vertices.

        Raises
        ------
        ValueError
            an unknown layer, a face out of range or on a flexible face, a bad
            angle, view or frame, or a failed solve.
        """
        with self.lock:
            chain = self.chain(layer, "partition", "blend_system")
            face = whole_number(face, "face", 0, len(self.target_mesh().faces))
            frame = whole_number(frame, "frame", 0, self.animation().n_frames)
            angle = finite_number(angle, "angle")
            view = None if view_rotation is None else view_matrix(view_rotation)
            parts = self.value(str(chain.partition)).parts
            if parts[face] < 0:
                raise ValueError(f"face {face} is flexible in {layer!r}'s partition; "
                                 "pick a face of a stiff part")
            part_faces = np.flatnonzero(parts == parts[face])
            for spec in self._pose_specs(chain, part_faces, angle, view, frame):
                self.graph.nodes[spec.id] = spec
            frame_node = f"{TRANSIENT_PREFIX}pose_frame"
            start = time.perf_counter()
            # A preview the graph's checks refuse (an angle beyond the pose node's range)
            # or that fails must not stay in the graph: every later run would refuse it.
            try:
                try:  # the session checks the graph first, as every run does
                    result = self.session.run([frame_node])
                except GraphError as error:
                    raise ValueError(str(error)) from None
                if result.failures:
                    raise ValueError(f"the pose could not be solved: {result.failures[0]}")
            except ValueError:
                self.discard_pose()
                raise
            self.pose_faces = part_faces
            self.last_preview = (result, time.perf_counter() - start)
            return result[frame_node].frames[0]

    def commit_pose(self, layer: str, face: int, angle: float,
                    view_rotation: np.ndarray | None = None, frame: int = 0) -> Edit:
        """Make a pose edit part of the result: the preview's nodes (all but the one-frame
        transfer) join the graph under the layer's name, and their rotations feed the
        result's transfer, applied to every frame, after the poses committed before.

        Arguments as :meth:`preview_pose`. Returns the edit; its ``node_id`` is the
        new pose node, ``faces`` the part turned.
        """
        with self.lock:
            self.preview_pose(layer, face, angle, view_rotation, frame)
            chain = self.chain(layer)
            stem = unused_name(self.graph, f"{chain.layer_node or layer}_pose",
                               ("part", "selection", "weights"))
            names = {f"{TRANSIENT_PREFIX}pose_{role}": f"{stem}_{role}" for role in POSE_ROLES}
            names[f"{TRANSIENT_PREFIX}pose_rotations"] = stem
            faces = self.pose_faces

            def apply() -> None:
                self.discard_pose(keep_roles=("part", "selection", "weights", "rotations"))
                committed = renamed(self.graph.nodes, names)
                moved = [committed.pop(names[f"{TRANSIENT_PREFIX}pose_{role}"])
                         for role in ("part", "selection", "weights", "rotations")]
                self.graph.nodes = inserted_before(committed, self.result_node, moved)
                self.graph.nodes[self.result_node].inputs["rotations"] = stem

            return self._edit(f"pose {stem}: {len(faces)} faces turned {angle:.0f} degrees",
                              stem, apply, {"rotations": stem, "angle": angle}, faces)

    def discard_pose(self, keep_roles: Sequence[str] = ()) -> None:
        """Drop the pose preview's nodes (those of ``keep_roles`` stay)."""
        with self.lock:
            keep = {f"{TRANSIENT_PREFIX}pose_{role}" for role in keep_roles}
            self.graph.nodes = {k: s for k, s in self.graph.nodes.items()
                                if not k.startswith(TRANSIENT_PREFIX) or k in keep}

    # -- files ------------------------------------------------------------------------
    def saved_graph(self) -> Graph:
        """The graph as it is saved: without the pose preview's nodes."""
        graph = Graph(self.graph.base_dir)
        graph.nodes = kept_nodes(self.graph.nodes)
        return graph

    def save(self, name: str, overwrite: bool = False) -> Path:
        """Write the graph, edits included, as ``name`` inside the graph's folder.

        A file that exists (the graph the studio opened among them) is replaced
        only when ``overwrite`` says so.

        Raises
        ------
        ValueError
            the name is not a ``.json`` name directly in the folder, the file
            exists and ``overwrite`` is false, or writing failed.
        """
        folder = Path(self.graph.base_dir)
        path = inside_folder(folder, name)
        # The graph's relative file paths are relative to its folder: a graph saved
        # elsewhere, even in a subfolder, would point at files that are not there.
        if path.parent != folder.resolve():
            raise ValueError(f"save the graph directly in its folder, not in {path.parent}")
        with self.lock:
            if path.exists() and not overwrite:
                raise ValueError(f"{path.name} already exists and was kept: save under "
                                 "another name, or confirm the overwrite")
            try:
                save_graph(self.saved_graph(), path)
            except OSError as error:
                raise ValueError(f"could not write {path.name}: {error}") from error
        return path

    def export(self, name: str) -> Edit:
        """Write the result animation as ``name`` (.glb, .npz or .pc2) inside the graph's
        folder, through a ``save_animation`` node that is in the graph for this run only.

        Returns the edit: ``node_id`` is the path written, ``result`` the run that wrote it.

        Raises
        ------
        ValueError
            the name is outside the folder or of another format, or writing failed.
        """
        path = inside_folder(Path(self.graph.base_dir), name, EXPORT_SUFFIXES)
        node = f"{TRANSIENT_PREFIX}export"
        with self.lock:
            self.graph.nodes[node] = NodeSpec(node, SAVE_ANIMATION_TYPE, {"path": str(path)},
                                              {"animation": self.result_ref},
                                              cache=CachePolicy.ALWAYS.value)
            start = time.perf_counter()
            try:
                result = self.session.run([node])
            finally:
                del self.graph.nodes[node]
            if result.failures:
                raise ValueError(f"export failed: {result.failures[0]}")
            return Edit(f"export {path.name}", str(path), {"path": str(path)}, result,
                        time.perf_counter() - start)
