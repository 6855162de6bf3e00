"""The studio's reading and rewriting of graphs: layers, their chains, the result.

A *layer* is a ``scribble`` node whose marks reach a ``blend`` or
``compound`` node: the paper's chain of one source animation laid over the
target where the user scribbled. :func:`layer_chain` walks the graph from
the scribble to find the rest of that chain (source, indicator, markers,
warp, partition, weights, the layer node); the recipes
(:func:`animsynth.nodes.recipes.layer_specs`) build a new chain, and
:func:`rewired` / :func:`private_nodes` take one out.

These functions read node specs and port type names; node types are named
through the recipes module.
"""

from __future__ import annotations

from dataclasses import dataclass

import networkx as nx

from animsynth.graph import registry
from animsynth.graph.errors import GraphError, Problem
from animsynth.graph.model import Graph, NodeSpec, OutputRef
from animsynth.nodes.recipes import LAYER_SUFFIXES as CHAIN_SUFFIXES
from animsynth.nodes.recipes import LAYER_TYPES, POSE_TYPE, SCRIBBLE_TYPE, TRANSFER_TYPE

# Node ids the studio adds beside a layer's chain: a creature source, new markers.
LAYER_SUFFIXES = ("source", "markers") + CHAIN_SUFFIXES


def node_of(ref: str | None) -> str | None:
    """The node id of a ``"node.port"`` reference (None stays None)."""
    return None if ref is None else OutputRef.parse(ref).node


def input_ref(graph: Graph, node_id: str | None, port: str) -> str | None:
    """Where one (single) input of a node comes from, or None when unset or unknown."""
    spec = graph.nodes.get(node_id) if node_id is not None else None
    source = spec.inputs.get(port) if spec is not None else None
    return source if isinstance(source, str) else None


def spelled(graph: Graph, ref: str) -> str:
    """A reference with its port named: ``"target"`` is ``"target.mesh"`` when ``mesh``
    is the node's default output (an unknown node's reference stays as it is)."""
    parsed = OutputRef.parse(ref)
    spec = graph.nodes.get(parsed.node)
    if parsed.port is not None or spec is None:
        return ref
    return f"{parsed.node}.{registry.get(spec.type).default_output()}"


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


def scribble_nodes(graph: Graph) -> list[str]:
    """The layers the studio edits: scribble nodes in file order, except those that
    only choose a part to pose (their marks reach a pose node but no layer node)."""
    dag = graph.dag
    layers = []
    for node_id, spec in graph.nodes.items():
        if spec.type != SCRIBBLE_TYPE:
            continue
        below = {graph.nodes[d].type for d in nx.descendants(dag, node_id)}
        if POSE_TYPE not in below or below & set(LAYER_TYPES):
            layers.append(node_id)
    return layers


def warp_between(graph: Graph, source_mesh: str, target_mesh: str) -> NodeSpec | None:
    """The first node that fits ``source_mesh`` onto ``target_mesh`` by markers (a warp:
    it reads them on its ``source``, ``target`` and ``markers`` inputs), or None."""
    wanted = [spelled(graph, source_mesh), spelled(graph, target_mesh)]
    for spec in graph.nodes.values():
        refs = [input_ref(graph, spec.id, port) for port in ("source", "target", "markers")]
        if None not in refs and [spelled(graph, str(ref)) for ref in refs[:2]] == wanted:
            return spec
    return None


def is_one_frame_transfer(spec: NodeSpec) -> bool:
    """Whether a node is a transfer that solves chosen frames only (a pose preview)."""
    return spec.type == TRANSFER_TYPE and spec.params.get("frames") is not None


def result_ref(graph: Graph) -> str:
    """The result animation: the last Animation output with no Animation downstream,
    not counting transfers of chosen frames only (a pose edit's frame on screen).

    Raises
    ------
    GraphError
        the graph makes no animation.
    """
    dag = graph.dag

    def animates(node_id: str) -> bool:
        return (not is_one_frame_transfer(graph.nodes[node_id])
                and bool(output_refs_of_type(graph, node_id, "Animation")))

    for node_id in reversed(list(graph.nodes)):
        if animates(node_id) and not any(animates(d) for d in nx.descendants(dag, node_id)):
            return output_refs_of_type(graph, node_id, "Animation")[0]
    raise GraphError([Problem("(graph)", "it makes no animation for the studio to play")])


def target_mesh_ref(graph: Graph, result: str) -> str:
    """The mesh the result animates: the one its transfer's system is built on.

    Raises
    ------
    GraphError
        the result is not a transfer on a system with a mesh.
    """
    system = node_of(input_ref(graph, node_of(result), "system"))
    mesh = input_ref(graph, system, "mesh")
    if mesh is None:
        raise GraphError([Problem(f"nodes.{node_of(result)}", "the studio edits graphs whose "
                                  "animation is a transfer onto a target mesh (a transfer "
                                  "node whose system input is a transfer_system of the mesh)")])
    return mesh


@dataclass(frozen=True)
class LayerChain:
    """The nodes of one layer, found from its scribble; None where the graph has none.

    Attributes are references (``"node.port"`` or ``"node"``) except the node
    ids ``scribble``, ``layer_node``, ``warp`` and ``markers_node``.
    """

    scribble: str
    layer_node: str | None
    selection: str | None
    weights: str | None
    blend_system: str | None
    partition: str | None
    indicator: str | None
    source: str | None
    warp: str | None
    source_mesh: str | None
    markers: str | None

    @property
    def markers_node(self) -> str | None:
        """The id of the node giving the layer's markers, or None when it has none."""
        return node_of(self.markers)


def layer_chain(graph: Graph, scribble: str) -> LayerChain:
    """Walk from a scribble to the rest of its layer (see :class:`LayerChain`).

    The layer node is the first blend or compound downstream of the
    scribble; its ``layer`` input is the mapped source (map_gradients), whose
    ``gradients`` come from the source animation and whose correspondence
    from the warp that holds the markers.
    """
    dag = graph.dag
    below = nx.descendants(dag, scribble)
    layer_node = next((n for n, spec in graph.nodes.items()
                       if n in below and spec.type in LAYER_TYPES), None)
    mapped = node_of(input_ref(graph, layer_node, "layer"))
    warp = node_of(input_ref(graph, node_of(input_ref(graph, mapped, "correspondence")), "source"))
    selection = downstream_ref(graph, scribble, "Selection")
    weights = downstream_ref(graph, scribble, "Weights")
    partition = input_ref(graph, node_of(selection), "partition")
    return LayerChain(
        scribble=scribble, layer_node=layer_node, selection=selection, weights=weights,
        blend_system=input_ref(graph, node_of(weights), "system"), partition=partition,
        indicator=input_ref(graph, node_of(partition), "flexibility"),
        source=input_ref(graph, node_of(input_ref(graph, mapped, "gradients")), "animation"),
        warp=warp if warp in graph.nodes else None,
        source_mesh=input_ref(graph, warp, "source"), markers=input_ref(graph, warp, "markers"))


def readers(graph: Graph, node_id: str) -> list[tuple[str, str]]:
    """(reading node, its input port) for every input that reads from ``node_id``."""
    return [(spec.id, port) for spec in graph.nodes.values()
            for port, ref in spec.input_refs() if ref.node == node_id]


def rewired(graph: Graph, old: str, new: str | None) -> dict[str, NodeSpec]:
    """The graph's specs with every input reading ``old`` reading ``new`` instead;
    with ``new`` None those inputs are dropped (an optional base becomes the rest pose)."""
    nodes = {}
    for node_id, spec in graph.nodes.items():
        inputs: dict[str, str | list[str]] = {}
        for port, source in spec.inputs.items():
            if isinstance(source, list):
                kept = [new if node_of(s) == old else s for s in source]
                inputs[port] = [s for s in kept if s is not None]
            elif node_of(source) == old:
                if new is not None:
                    inputs[port] = new
            else:
                inputs[port] = source
        nodes[node_id] = NodeSpec(spec.id, spec.type, dict(spec.params), inputs, spec.cache)
    return nodes


def private_nodes(graph: Graph, layer_node: str) -> set[str]:
    """The nodes that go when a layer goes: the layer node, what feeds it and nothing
    else that stays, and the sinks (pictures, savers) that read any of those.

    The layers below (the layer's ``base`` and what feeds it) are never among
    them. Call on the graph after the layer node's readers were rewired.
    """
    dag = graph.dag
    base = node_of(input_ref(graph, layer_node, "base"))
    below = ({base} | nx.ancestors(dag, base)) if base else set()
    candidates = ({layer_node} | nx.ancestors(dag, layer_node)) - below
    outside_readers = {reader for node in candidates for reader in dag.successors(node)} - candidates
    sinks = {reader for reader in outside_readers if dag.out_degree(reader) == 0}
    needed = set()
    for reader in outside_readers - sinks:
        needed |= nx.ancestors(dag, reader)
    gone = candidates - needed
    # A sink goes with any of its inputs (it could not run without it), and only then.
    return gone | {sink for sink in sinks if any(node in gone for node in dag.predecessors(sink))}


def unused_name(graph: Graph, stem: str, suffixes: tuple[str, ...]) -> str:
    """``stem`` (or ``stem2``, ``stem3``...) such that no ``stem_suffix`` id is taken."""
    for count in range(1, len(graph.nodes) + 2):
        name = stem if count == 1 else f"{stem}{count}"
        if name not in graph.nodes and not any(f"{name}_{s}" in graph.nodes for s in suffixes):
            return name
    raise AssertionError("unreachable: more names were tried than there are nodes")


def inserted_before(nodes: dict[str, NodeSpec], anchor: str,
                    new: list[NodeSpec]) -> dict[str, NodeSpec]:
    """The specs with ``new`` placed just before ``anchor``, so that a saved file
    lists a layer's nodes before the transfer that reads them."""
    result: dict[str, NodeSpec] = {}
    for node_id, spec in nodes.items():
        if node_id == anchor:
            result.update((s.id, s) for s in new)
        result[node_id] = spec
    return result


def renamed(nodes: dict[str, NodeSpec], names: dict[str, str]) -> dict[str, NodeSpec]:
    """The specs with node ids changed by ``names`` (old -> new), references included."""
    def ref(text: str) -> str:
        parsed = OutputRef.parse(text)
        return str(OutputRef(names.get(parsed.node, parsed.node), parsed.port))

    result = {}
    for node_id, spec in nodes.items():
        inputs = {port: [ref(s) for s in source] if isinstance(source, list) else ref(source)
                  for port, source in spec.inputs.items()}
        new_id = names.get(node_id, node_id)
        result[new_id] = NodeSpec(new_id, spec.type, dict(spec.params), inputs, spec.cache)
    return result
