"""The catalog of node types, by type id.

Node types register themselves with the :func:`register` class decorator
when their module is imported; ``animsynth.nodes`` imports every algorithm
module, so importing it fills the catalog.
"""

from __future__ import annotations

import difflib

from animsynth.graph.node import Node

_TYPES: dict[str, type[Node]] = {}


def register(node_type: type[Node]) -> type[Node]:
    """Add a node type to the catalog; a class decorator.

    Raises
    ------
    TypeError
        the declaration is inconsistent, or another class already has this type id.
    """
    problems = node_type.declaration_problems()
    if problems:
        raise TypeError(f"node type {node_type.__name__}: " + "; ".join(problems))
    existing = _TYPES.get(node_type.type_id)
    if existing is not None and _qualified(existing) != _qualified(node_type):
        raise TypeError(
            f"type id {node_type.type_id!r} is already taken by {_qualified(existing)}"
        )
    _TYPES[node_type.type_id] = node_type
    return node_type


def get(type_id: str) -> type[Node] | None:
    """The node type with this id, or None."""
    return _TYPES.get(type_id)


def type_ids() -> list[str]:
    """Every registered type id, sorted."""
    return sorted(_TYPES)


def suggest(name: str, candidates) -> str:
    """' (did you mean ...?)' for the closest candidate, or '' when none is close."""
    close = difflib.get_close_matches(name, list(candidates), n=1)
    return f" (did you mean {close[0]!r}?)" if close else ""


def _qualified(cls: type) -> str:
    return f"{cls.__module__}.{cls.__qualname__}"
