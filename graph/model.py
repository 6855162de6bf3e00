"""Graphs as plain data: node specs by id, and the networkx DAG they imply.

A :class:`NodeSpec` holds what a graph file says about one node: its type,
the parameters it sets (defaults are not stored, so that saving gives back
the file that was loaded) and where each input comes from, as a reference
``"node"`` (that node's first output) or ``"node.port"``. A :class:`Graph`
is an ordered dict of specs plus the folder relative paths start from; its
:attr:`Graph.dag` is derived from the specs whenever it is asked for.

Building in Python checks each node as it is added, so a type mismatch is an
error at build time:

>>> from animsynth.graph import Graph
>>> import animsynth.nodes.steps  # fills the catalog
>>> g = Graph()
>>> bird = g.add("bird", "creature", kind="bird")
>>> g.add("big", "transform", mesh=bird["mesh"], scale=[2.0, 2.0, 2.0])
OutputRef(node='big', port=None)
>>> g.add("wrong", "transform", mesh=bird["landmarks"])
Traceback (most recent call last):
  ...
animsynth.graph.errors.GraphError: nodes.wrong.inputs.mesh: type mismatch: ...
"""

from __future__ import annotations

import copy
import re
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import networkx as nx

from animsynth.graph import registry
from animsynth.graph.errors import GraphError, Problem

ID_PATTERN = re.compile(r"^[A-Za-z_][A-Za-z0-9_\-]*$")


@dataclass(frozen=True)
class OutputRef:
    """One output port of one node: what an input connects to."""

    node: str
    port: str | None = None  # None: the node's default (first) output

    def __str__(self) -> str:
        return self.node if self.port is None else f"{self.node}.{self.port}"

    def __getitem__(self, port: str) -> OutputRef:
        return OutputRef(self.node, port)

    @staticmethod
    def parse(text: str) -> OutputRef:
        node, _, port = text.partition(".")
        return OutputRef(node, port or None)


@dataclass
class NodeSpec:
    """What a graph says about one node."""

    id: str
    type: str
    params: dict[str, Any] = field(default_factory=dict)
    inputs: dict[str, str | list[str]] = field(default_factory=dict)
    cache: str | None = None  # overrides the node type's policy when set

    def input_refs(self) -> Iterator[tuple[str, OutputRef]]:
        """(input port, upstream output) for every connection, ``many`` ports expanded."""
        for port, source in self.inputs.items():
            for text in source if isinstance(source, list) else [source]:
                if isinstance(text, str):
                    yield port, OutputRef.parse(text)

    def to_json(self) -> dict[str, Any]:
        data: dict[str, Any] = {"type": self.type}
        if self.params:
            data["params"] = copy.deepcopy(self.params)
        if self.inputs:
            data["inputs"] = copy.deepcopy(self.inputs)
        if self.cache is not None:
            data["cache"] = self.cache
        return data


class Graph:
    """An ordered set of node specs and the folder their relative paths start from.

    Parameters
    ----------
    base_dir : folder that relative ``path`` parameters are relative to
        (the graph file's folder); the current folder when None.
    """

    def __init__(self, base_dir: str | Path | None = None) -> None:
        self.nodes: dict[str, NodeSpec] = {}
        self.base_dir = Path(base_dir) if base_dir is not None else Path.cwd()

    # -- building ---------------------------------------------------------------------
    def add(self, node_id: str, type_id: str, cache: str | None = None, **values: Any) -> OutputRef:
        """Add a node; keyword arguments are its inputs and parameters, by name.

        Inputs take an :class:`OutputRef` (what ``add`` returns, optionally
        indexed by port: ``horse["mesh"]``), a ``"node.port"`` string, or a
        list of them for ``many`` ports.

        Raises
        ------
        GraphError
            every problem with this node: unknown type or names, bad values,
            unknown upstream nodes, mismatched port types.
        """
        from animsynth.graph.validate import node_problems  # validate imports this module

        node_type = registry.get(type_id)
        params, inputs = {}, {}
        for name, value in values.items():
            if node_type is not None and name in node_type.inputs:
                inputs[name] = _ref_json(value)
            else:
                params[name] = value
        spec = NodeSpec(node_id, type_id, params, inputs, cache)
        problems = [] if node_id not in self.nodes else [
            Problem(f"nodes.{node_id}", "a node with this id already exists")
        ]
        problems += node_problems(spec, self.nodes, self.base_dir)
        if problems:
            raise GraphError(problems)
        self.nodes[node_id] = spec
        return OutputRef(node_id)

    def set(self, node_id: str, param: str, value: Any) -> None:
        """Set one parameter of one node, checking the value.

        Raises
        ------
        GraphError
            unknown node or parameter, or a bad value.
        """
        from animsynth.graph.validate import param_problems

        if node_id not in self.nodes:
            raise GraphError([Problem(f"nodes.{node_id}", "no such node"
                                      + registry.suggest(node_id, self.nodes))])
        spec = self.nodes[node_id]
        trial = dict(spec.params, **{param: value})
        problems = param_problems(NodeSpec(spec.id, spec.type, trial, spec.inputs),
                                  self.base_dir, only=param)
        if problems:
            raise GraphError(problems)
        spec.params[param] = value

    # -- views ------------------------------------------------------------------------
    @property
    def dag(self) -> nx.DiGraph:
        """The dependency DAG: a node per spec, an edge per upstream node, with the
        ports it connects as ``ports``: a list of (output port, input port)."""
        dag = nx.DiGraph()
        for spec in self.nodes.values():
            dag.add_node(spec.id, spec=spec)
        for spec in self.nodes.values():
            for port, ref in spec.input_refs():
                if ref.node in self.nodes:
                    if not dag.has_edge(ref.node, spec.id):
                        dag.add_edge(ref.node, spec.id, ports=[])
                    dag.edges[ref.node, spec.id]["ports"].append((ref.port, port))
        return dag

    def resolve_path(self, value: str) -> Path:
        """A path parameter made absolute against the graph's folder."""
        path = Path(value).expanduser()
        return path if path.is_absolute() else self.base_dir / path

    # -- plain data -------------------------------------------------------------------
    def to_json(self) -> dict[str, Any]:
        return {"animsynth": 1, "nodes": {i: s.to_json() for i, s in self.nodes.items()}}

    def copy(self) -> Graph:
        other = Graph(self.base_dir)
        other.nodes = copy.deepcopy(self.nodes)
        return other

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Graph) and self.to_json() == other.to_json()

    def __repr__(self) -> str:
        return f"Graph({len(self.nodes)} nodes, base_dir={str(self.base_dir)!r})"


def _ref_json(value: Any) -> str | list[str]:
    if isinstance(value, (list, tuple)):
        return [str(v) for v in value]
    return str(value)
