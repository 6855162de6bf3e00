"""Recipes: what determines a node's outputs, and the key that names them.

A node's recipe is its type id and version, its parameters in canonical form
(defaults included, output paths absolute), the content hashes of its inputs
and of the files it reads. Its key (:func:`animsynth.graph.hashing.recipe_key`)
is what the caches are indexed by.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from animsynth.graph.hashing import file_hash, recipe_key
from animsynth.graph.model import Graph, NodeSpec
from animsynth.graph.node import CachePolicy, Node


@dataclass(frozen=True)
class Recipe:
    """What determines a node's outputs, and its key."""

    key: str
    params: dict[str, Any]
    inputs: dict[str, Any]
    files: dict[str, str]

    def record(self) -> dict[str, Any]:
        return {"key": self.key, "params": self.params, "inputs": self.inputs,
                "files": self.files}


def key_params(spec: NodeSpec, node_type: type[Node], graph: Graph) -> dict[str, Any]:
    """Every parameter in canonical form, defaults included; output paths made absolute."""
    params = {}
    for name, param in node_type.params.items():
        value = param.coerce(spec.params.get(name, param.default))
        if param.kind == "output_path" and value is not None:
            value = str(graph.resolve_path(value).resolve())
        params[name] = value
    return params


def compute_params(spec: NodeSpec, node_type: type[Node], graph: Graph) -> dict[str, Any]:
    """The parameters as ``compute`` receives them: paths absolute."""
    params = key_params(spec, node_type, graph)
    for name, param in node_type.params.items():
        if param.kind == "path" and params[name] is not None:
            params[name] = str(graph.resolve_path(params[name]))
    return params


def recipe_of(spec: NodeSpec, node_type: type[Node], graph: Graph,
              input_hashes: dict[str, Any]) -> Recipe:
    """The recipe of a node whose inputs have the given content hashes.

    Raises
    ------
    FileNotFoundError
        a path parameter names nothing.
    """
    params = key_params(spec, node_type, graph)
    files = {name: file_hash(graph.resolve_path(params[name]))
             for name, p in node_type.params.items()
             if p.kind == "path" and params[name] is not None}
    key = recipe_key(node_type.type_id, node_type.version, params, input_hashes, files)
    return Recipe(key, params, input_hashes, files)


def cache_policy(spec: NodeSpec, node_type: type[Node]) -> CachePolicy:
    """The node's cache policy: the graph's, else its type's.

    Raises
    ------
    ValueError
        an unknown policy (validation reports it first, with its location).
    """
    return CachePolicy.parse(spec.cache or node_type.cache, f"node '{spec.id}': cache")
