"""One decision per node, cached or recompute and why, for every way of running a graph.

``plan`` (a dry run), the local executor and any other backend ask the same
:class:`Resolver`, so what a plan says is what a run does:

- :meth:`Resolver.resolve` takes a node and the content hashes of its inputs,
  makes the node's recipe key and looks it up in the memory tier, then the
  disk tier (both a :class:`~animsynth.runtime.cache.Store`): a usable entry (its
  outputs all there, the files it wrote unchanged) makes the node ``cached``;
  anything else ``recompute``, with the reason (a parameter changed, an input
  changed, its file changed, it never ran, its entry is gone, a file it
  wrote is missing). A node whose inputs are not known yet (an upstream node
  recomputes) ``depends``: it stays cached when the upstream output comes out
  the same (early cutoff).
- :meth:`Resolver.kept` says whether a cached node's output value can be had
  without computing it: held in memory, or stored on disk. A value that is
  neither (a factorization made in another process) is computed again when a
  recomputing node reads it, and both the plan and the run say so with
  :func:`not_kept_reason`.

The resolver reads the caches but never writes them, and computes nothing.
Its verdicts are :class:`Decision` members, strings in JSON (``plan --json``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from animsynth.graph import registry
from animsynth.graph.enums import StrEnum
from animsynth.graph.model import Graph, NodeSpec
from animsynth.graph.node import CachePolicy, Node
from animsynth.runtime.cache import Entry, Store
from animsynth.runtime.events import FIRST_RUN
from animsynth.runtime.recipe import Recipe, cache_policy, recipe_of


class Decision(StrEnum):
    """What a run does with a node (``plan --json``'s ``verdict``)."""

    CACHED = "cached"
    RECOMPUTE = "recompute"
    DEPENDS = "depends"  # an input recomputes: cached again only if it comes out the same


@dataclass(frozen=True)
class Verdict:
    """What a run will do with a node: ``status`` (cached | recompute), the node's
    recipe, the cache entry found (usable when cached), and why."""

    status: Decision
    recipe: Recipe
    entry: Entry | None
    reason: str


class Resolver:
    """Decides, node by node, against a memory cache, an optional disk cache and the
    record of the graph's last run (the recipes ``plan`` compares with)."""

    def __init__(self, graph: Graph, memory: Store, disk: Store | None,
                 record: dict[str, Any]) -> None:
        self.graph = graph
        self.memory = memory
        self.disk = disk
        self.record = record

    def resolve(self, node_id: str, input_hashes: dict[str, Any]) -> Verdict:
        """The verdict on one node whose inputs have the given content hashes.

        Raises
        ------
        OSError
            a file the node reads cannot be hashed (missing, unreadable).
        """
        spec = self.graph.nodes[node_id]
        node_type = registry.get(spec.type)
        recipe = recipe_of(spec, node_type, self.graph, input_hashes)
        entry = None
        if cache_policy(spec, node_type) is not CachePolicy.ALWAYS:
            entry = self.memory.get(recipe.key)  # a lookup; values are read later
            if entry is None and self.disk is not None:
                entry = self.disk.get(recipe.key)
            if entry is not None and set(entry.hashes) != set(node_type.outputs):
                entry = None  # an entry of another version of the node, or damaged
            if entry is not None and entry.files_intact():
                return Verdict(Decision.CACHED, recipe, entry, "same recipe as a cached run")
        return Verdict(Decision.RECOMPUTE, recipe, entry,
                       why(recipe, self.record.get(node_id), spec, node_type, entry))

    def kept(self, node_id: str, entry: Entry, port: str) -> bool:
        """Whether a cached node's output ``port`` can be read without computing it."""
        node_type = registry.get(self.graph.nodes[node_id].type)
        if port in entry.values:
            return True
        return (self.disk is not None and port in entry.stored
                and not node_type.outputs[port].memory_only)


def not_kept_reason(reader: str) -> str:
    """Why a node found cached is computed again: ``reader`` needs an output of it that is
    kept nowhere (memory only, made in another process, or evicted)."""
    return f"its outputs are not kept (memory only, or evicted) and '{reader}' reads them"


def why(recipe: Recipe, previous: dict[str, Any] | None, spec: NodeSpec,
        node_type: type[Node], entry: Entry | None) -> str:
    """Why a node recomputes: what differs from the recipe recorded at its last run."""
    if cache_policy(spec, node_type) is CachePolicy.ALWAYS:
        return f"cache policy '{CachePolicy.ALWAYS}'"
    if entry is not None:
        return "a file it wrote is missing or was changed"
    if previous is None:
        return FIRST_RUN
    reasons = []
    for name, value in recipe.params.items():
        old = previous["params"].get(name)
        if old != value:
            reasons.append(f"parameter {name} changed ({_short(old)} -> {_short(value)})")
    for port in sorted(set(recipe.inputs) | set(previous["inputs"])):
        if recipe.inputs.get(port) != previous["inputs"].get(port):
            reasons.append(f"input {port} changed")
    for name in sorted(set(recipe.files) | set(previous["files"])):
        if recipe.files.get(name) != previous["files"].get(name):
            reasons.append(f"the file of {name} changed")
    if not reasons:
        reasons.append("node version changed" if recipe.key != previous["key"]
                       else "its cache entry is gone (evicted, or another cache folder)")
    return "; ".join(reasons)


def _short(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 40 else text[:37] + "..."
