"""The engine's model: port types, node declarations, the catalog, graphs, files, hashing.

Nothing here knows about geometry; node types live in ``animsynth.nodes``.
"""

from animsynth.graph import types
from animsynth.graph.errors import (
    GraphError,
    InputError,
    NodeFailed,
    Problem,
    UnhashableValueError,
    is_input_error,
)
from animsynth.graph.fileformat import load_graph, save_graph
from animsynth.graph.model import Graph, NodeSpec, OutputRef
from animsynth.graph.node import REQUIRED, Context, In, Node, Out, Param
from animsynth.graph.registry import register

__all__ = [
    "types", "GraphError", "InputError", "NodeFailed", "Problem", "UnhashableValueError",
    "is_input_error",
    "load_graph", "save_graph", "Graph", "NodeSpec", "OutputRef", "REQUIRED", "Context",
    "In", "Node", "Out", "Param", "register",
]
