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
    return Suggester(candidates)(name)


class Suggester:
    """:func:`suggest` against one set of candidates, indexed once for many questions.

    difflib's comparison is slow, so among many candidates (the node ids of a big
    graph) only up to :attr:`POOL` that begin like the name and are about as long
    are compared: asking about every dangling reference of 8,000 bad nodes against
    all ids took minutes.
    """

    POOL = 200

    def __init__(self, candidates) -> None:
        self.buckets: dict[tuple[str, int], list[str]] = {}
        for candidate in candidates:
            if isinstance(candidate, str):
                self.buckets.setdefault((candidate[:1], len(candidate)), []).append(candidate)

    def __call__(self, name: str) -> str:
        slack = 2 + len(name) // 4
        pool: list[str] = []
        for length in range(max(0, len(name) - slack), len(name) + slack + 1):
            pool += self.buckets.get((name[:1], length), [])[: self.POOL - len(pool)]
            if len(pool) >= self.POOL:
                break
        close = difflib.get_close_matches(name, pool, n=1)
        return f" (did you mean {close[0]!r}?)" if close else ""


def _qualified(cls: type) -> str:
    return f"{cls.__module__}.{cls.__qualname__}"
