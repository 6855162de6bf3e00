"""The paper's layer chain, written once: source to layer, as nodes of a graph.

One layer of the paper (sections 3-4) is a chain of eleven steps::

    source -> gradients -> indicator --------------------\\
    markers -> warp -> correspondence -> map_gradients    partition -> select -> blend_weights -> layer
                                   \\--------------------/  scribble -/   blend_system -/

:func:`layer_specs` gives the chain's node specs for one layer (the studio
inserts them into a graph it edits), :func:`add_layer` adds them to a
:class:`~animsynth.graph.Graph` being built in Python (the bench, the tests
and the README's example), and :func:`add_transfer` adds the solve that turns
the laid gradients into the target's animation (Eq. 6). The chain's node ids
are the layer's name and a suffix (``legs_warp``, ``legs_weights``...), so
several layers live in one graph; :data:`LAYER_SUFFIXES` lists them.

The node types are named here by the step classes' ``type_id`` and nothing
else, so that applications (the studio, the bench) that read or write graphs
refer to node types through this module and not by string literals.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from animsynth.graph.model import Graph, NodeSpec, OutputRef
from animsynth.nodes.kernels.layering import (
    LayerMode,
    LayerRecipe,
    laid_frames,
    layer_length,
    layer_mode,
    wrap_of,
)
from animsynth.nodes.kernels.pose import posed_gradients, posed_moved_faces, turned_faces
from animsynth.nodes.kernels.transfer import frame_solver
from animsynth.nodes.steps.correspondence import Correspondence, MapGradients
from animsynth.nodes.steps.creatures import CreatureMarkersNode, CreatureNode
from animsynth.nodes.steps.gradients import Gradients
from animsynth.nodes.steps.indicator import Indicator
from animsynth.nodes.steps.io import LoadMarkers, SaveAnimation
from animsynth.nodes.steps.layers import Blend, Compound, LayerNode
from animsynth.nodes.steps.partition import PartitionNode
from animsynth.nodes.steps.pose import Pose
from animsynth.nodes.steps.scribble import Scribble, Select
from animsynth.nodes.steps.transfer import Transfer, TransferSystem
from animsynth.nodes.steps.warp import Warp
from animsynth.nodes.steps.weights import BlendSystem, BlendWeights

SCRIBBLE_TYPE = Scribble.type_id
SELECT_TYPE = Select.type_id
BLEND_WEIGHTS_TYPE = BlendWeights.type_id
POSE_TYPE = Pose.type_id
TRANSFER_TYPE = Transfer.type_id
LAYER_TYPES = (Blend.type_id, Compound.type_id)
CREATURE_TYPE = CreatureNode.type_id
CREATURE_MARKERS_TYPE = CreatureMarkersNode.type_id
LOAD_MARKERS_TYPE = LoadMarkers.type_id
SAVE_ANIMATION_TYPE = SaveAnimation.type_id

LAYER_SUFFIXES = ("gradients", "indicator", "warp", "correspondence", "mapped", "partition",
                  "scribble", "selection", "blend_system", "weights")
"""The suffixes of a layer's node ids, in the order of the chain."""


def layer_ids(name: str) -> dict[str, str]:
    """The node id of every step of layer ``name``, by suffix (the layer node is ``name``)."""
    return {suffix: f"{name}_{suffix}" for suffix in LAYER_SUFFIXES}


def layer_specs(name: str, mode: str | LayerMode, source: str, source_mesh: str, target_mesh: str,
                markers: str | NodeSpec, base: str | None = None,
                scribble: dict[str, Any] | None = None,
                params: dict[str, dict[str, Any]] | None = None) -> list[NodeSpec]:
    """The node specs of a new layer ``name`` over ``base``: the paper's whole chain.

    Parameters
    ----------
    name : the layer node's id; the other nodes are ``name_gradients`` etc.
    mode : "blend" or "compound" (an unknown mode is an error)
    source, source_mesh : references to the source animation and its rest mesh
    target_mesh : reference to the target mesh
    markers : a reference to existing markers, or the spec of a new markers
        node (which is placed first)
    base : the gradients laid so far (the stack's top), None for the rest pose
    scribble : the scribble node's parameters (``faces``, ``spheres``, ...)
    params : extra parameters by suffix (``{"partition": {"gamma": 0.1}}``);
        the layer node's under ``"layer"``

    Returns
    -------
    list of NodeSpec, in an order a graph file can list them (inputs first)

    Examples
    --------
    >>> specs = layer_specs("legs", "blend", "horse.animation", "horse.mesh", "camel.mesh",
    ...                     "markers", scribble={"faces": [0, 1]})
    >>> [spec.id for spec in specs][:3], specs[-1].type
    (['legs_gradients', 'legs_indicator', 'legs_warp'], 'blend')
    """
    mode = layer_mode(str(mode))
    params = params or {}
    markers_nodes = [markers] if isinstance(markers, NodeSpec) else []
    markers_ref = markers.id if isinstance(markers, NodeSpec) else markers
    n = layer_ids(name)
    layer_inputs = {"layer": n["mapped"], "weights": n["weights"]}
    if base is not None:
        layer_inputs["base"] = base

    def spec(suffix: str, node_type: type, inputs: dict[str, str], own: dict | None = None) -> NodeSpec:
        return NodeSpec(n[suffix], node_type.type_id, {**(own or {}), **params.get(suffix, {})},
                        inputs)

    return markers_nodes + [
        spec("gradients", Gradients, {"animation": source}),
        spec("indicator", Indicator, {"mesh": source_mesh, "gradients": n["gradients"]}),
        spec("warp", Warp, {"source": source_mesh, "target": target_mesh, "markers": markers_ref}),
        spec("correspondence", Correspondence,
             {"source": f"{n['warp']}.source", "target": f"{n['warp']}.target"}),
        spec("mapped", MapGradients, {"gradients": n["gradients"],
                                      "correspondence": n["correspondence"]}),
        spec("partition", PartitionNode, {"flexibility": n["indicator"],
                                          "correspondence": n["correspondence"],
                                          "mesh": target_mesh}),
        spec("scribble", Scribble, {"mesh": target_mesh}, scribble),
        spec("selection", Select, {"partition": n["partition"], "scribble": n["scribble"]}),
        spec("blend_system", BlendSystem, {"mesh": target_mesh, "partition": n["partition"]}),
        spec("weights", BlendWeights, {"system": n["blend_system"], "selection": n["selection"]}),
        NodeSpec(name, mode.value, dict(params.get("layer", {})), layer_inputs),
    ]


@dataclass(frozen=True)
class Layer:
    """References to the outputs of one layer's steps in a graph (see :func:`add_layer`)."""

    name: str

    def __getitem__(self, suffix: str) -> OutputRef:
        """The default output of the step ``suffix`` (``layer["warp"]``), or of the layer node
        for ``"layer"``."""
        if suffix == "layer":
            return OutputRef(self.name)
        return OutputRef(layer_ids(self.name)[suffix])

    @property
    def gradients(self) -> OutputRef:
        """The laid gradients: the layer node's output."""
        return OutputRef(self.name)


def add_layer(graph: Graph, name: str, mode: str | LayerMode, source: str | OutputRef,
              source_mesh: str | OutputRef, target: str | OutputRef, markers: str | OutputRef,
              base: str | OutputRef | None = None, scribble: dict[str, Any] | None = None,
              params: dict[str, dict[str, Any]] | None = None) -> Layer:
    """Add the chain of :func:`layer_specs` to a graph being built in Python.

    Each node is added with :meth:`Graph.add`, so a wrong parameter or a
    type mismatch is reported at once, naming the node.

    Returns
    -------
    Layer : references to every step's output (``layer["weights"]``, ``layer.gradients``)
    """
    for spec in layer_specs(name, mode, str(source), str(source_mesh), str(target), str(markers),
                            None if base is None else str(base), scribble, params):
        graph.add(spec.id, spec.type, **spec.params, **spec.inputs)
    return Layer(name)


def add_transfer(graph: Graph, name: str, target: str | OutputRef, gradients: str | OutputRef,
                 **params: Any) -> OutputRef:
    """Add the target's factored system (``name_system``) and the solve (``name``) of
    Eq. 6 that turns laid gradients into the target's animation; returns the solve."""
    system = graph.add(f"{name}_system", TransferSystem.type_id, mesh=target)
    return graph.add(name, Transfer.type_id, system=system, gradients=gradients, **params)


# -- the frame on screen first ------------------------------------------------------------
@dataclass(frozen=True)
class FramePreview:
    """How the frame a user looks at is solved before the whole animation (progressive
    results): the result's transfer and the layer nodes that lay its gradients, lowest
    first, down to the gradients they were laid over (None: the rest pose)."""

    transfer: NodeSpec
    layers: tuple[NodeSpec, ...]
    base: str | None

    def refs(self) -> list[str]:
        """The outputs the preview reads: the layers' inputs and the transfer's others."""
        refs = [self.base] if self.base else []
        for spec in self.layers:
            refs += [str(ref) for port, ref in spec.input_refs() if port != "base"]
        refs += [str(ref) for port, ref in self.transfer.input_refs() if port != "gradients"]
        return refs

    def nodes(self) -> list[str]:
        """The nodes to run before :meth:`solve` (those of :meth:`refs`)."""
        return list(dict.fromkeys(OutputRef.parse(ref).node for ref in self.refs()))

    def solve(self, values: Any, frame: int) -> np.ndarray:
        """The result's vertices at ``frame``: one frame's blend a layer and one solve of
        Eq. 6, equal to that frame of the whole run.

        Parameters
        ----------
        values : the outputs of :meth:`refs` by reference, e.g. the result of a run of
            :meth:`nodes` (``session.run(preview.nodes())``) or a dict
        frame : int, a frame of the result; a later one is solved as the last

        Returns
        -------
        (n, 3) float64 array

        Examples
        --------
        >>> preview = frame_preview(session.graph, "result")          # doctest: +SKIP
        >>> vertices = preview.solve(session.run(preview.nodes()), 24)  # doctest: +SKIP
        """
        value = values.__getitem__
        base = value(self.base) if self.base else None
        n_frames = 1 if base is None else base.n_frames
        recipes = []
        for spec in self.layers:
            params = {**{name: p.default for name, p in LayerNode.params.items()}, **spec.params}
            layer = value(spec.inputs["layer"])
            weights = (value(spec.inputs["weights"]) if "weights" in spec.inputs
                       else np.ones(layer.n_faces))
            recipe = LayerRecipe(None, layer, np.asarray(weights, np.float64),
                                 layer_mode(spec.type), int(params["start"]),
                                 float(params["speed"]), wrap_of(params["wrap"]),
                                 int(params["fade"]))
            recipes.append(recipe)
            # The output length of each layer node (apply_layer's rule).
            n_frames = params["frames"] or max(n_frames, layer_length(
                layer.n_frames, recipe.start, recipe.speed, recipe.wrap, recipe.fade))
        frame = min(max(int(frame), 0), n_frames - 1)
        laid = laid_frames(base, recipes, frame, frame + 1)
        gradients, moved = laid.matrices, laid.moved
        inputs = dict(self.transfer.inputs)
        refs = inputs.get("weights", [])
        weights = [value(ref) for ref in (refs if isinstance(refs, list) else [refs])]
        optional = {port: value(inputs[port]) if port in inputs else None
                    for port in ("base", "source", "correspondence", "rotations")}
        if optional["rotations"] is not None:
            turned = turned_faces(optional["rotations"])
            gradients = posed_gradients(gradients, optional["rotations"], turned=turned)
            moved = posed_moved_faces(moved, turned, len(optional["rotations"]))
        solve = frame_solver(value(inputs["system"]), n_frames, optional["base"], weights,
                             optional["source"], optional["correspondence"],
                             bool(self.transfer.params.get("root_motion", False)))
        return solve(gradients, np.array([frame]), moved)[0]


def frame_preview(graph: Graph, result: str) -> FramePreview | None:
    """The :class:`FramePreview` of a transfer node, or None when its gradients are not
    laid by layer nodes (a plain transfer: nothing to gain) or it solves chosen frames."""
    transfer = graph.nodes[result]
    if transfer.type != TRANSFER_TYPE or transfer.params.get("frames") is not None:
        return None
    layers: list[NodeSpec] = []
    below: str | None = transfer.inputs.get("gradients")
    while below is not None and graph.nodes[OutputRef.parse(below).node].type in LAYER_TYPES:
        spec = graph.nodes[OutputRef.parse(below).node]
        layers.insert(0, spec)
        below = spec.inputs.get("base")
    return FramePreview(transfer, tuple(layers), below) if layers else None
