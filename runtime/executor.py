"""Running a graph: recipe keys, cache lookups, node computes, early cutoff.

Each node gets a *recipe key* from its type, version, parameters and the
content hashes of its inputs and files (:mod:`animsynth.runtime.recipe`), and
whether it is cached is the resolver's decision (:mod:`animsynth.runtime.resolver`),
the same one ``plan`` reports. A key found in
a cache is a hit: the entry's output hashes are enough to key the nodes
downstream, so a hit loads no values. A miss computes the node, loading the
input values it needs (from memory, then disk; an input whose values are not
kept anywhere, such as a factorization made in another process, is
recomputed on demand). Because keys are made of content hashes, a node that
recomputes to the same output leaves every key downstream unchanged: that
is early cutoff, and it needs no code of its own.

The caches are two :class:`~animsynth.runtime.cache.Store` tiers: a computed
node's entry goes to memory with all its values and, unless its cache policy
says otherwise, to disk with those that may be stored (not ``memory_only``;
the disk tier keeps what its codec can encode).

The order comes from :mod:`animsynth.runtime.scheduler`; the run is one
:class:`Execution` walking it. A failing node is recorded with its error,
its descendants are ``blocked``, and independent branches go on. Statuses
are :class:`~animsynth.runtime.events.Status` members.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass, field
from typing import Any, NoReturn

from animsynth.graph import registry
from animsynth.graph.errors import NodeFailed, is_input_error
from animsynth.graph.footprint import written_files
from animsynth.graph.hashing import content_hash
from animsynth.graph.model import Graph, NodeSpec
from animsynth.graph.node import CachePolicy, Context, Node
from animsynth.runtime import scheduler
from animsynth.runtime.cache import Entry, Store
from animsynth.runtime.events import Callback, NodeFinished, NodeProgress, NodeStarted, Status
from animsynth.runtime.recipe import Recipe, cache_policy, compute_params
from animsynth.runtime.resolver import Decision, Resolver, Verdict, not_kept_reason


@dataclass
class NodeState:
    """How one node fared in a run."""

    status: Status = Status.PENDING
    recipe: Recipe | None = None
    hashes: dict[str, str] = field(default_factory=dict)
    seconds: float = 0.0
    error: NodeFailed | None = None
    reason: str = ""
    warnings: list[str] = field(default_factory=list)
    files: dict[str, list[int]] = field(default_factory=dict)
    stored: frozenset[str] = frozenset()


class Execution:
    """One run of a graph against a memory cache, an optional disk cache and callbacks;
    what to compute is the :class:`~animsynth.runtime.resolver.Resolver`'s decision.
    The memory cache's owner starts its run (:meth:`MemoryCache.start_run`)."""

    def __init__(self, graph: Graph, memory: Store, disk: Store | None,
                 callbacks: list[Callback], record: dict[str, Any] | None = None) -> None:
        self.graph = graph
        self.resolver = Resolver(graph, memory, disk, record or {})
        self.dag = graph.dag
        self.memory = memory
        self.disk = disk
        self.callbacks = callbacks
        self.states: dict[str, NodeState] = {}
        self.values: dict[str, dict[str, Any]] = {}

    def emit(self, event) -> None:
        for callback in self.callbacks:
            callback(event)

    # -- the walk ---------------------------------------------------------------------
    def run(self, targets: list[str] | None = None) -> dict[str, NodeState]:
        needed = scheduler.needed_nodes(self.dag, targets)
        readers = scheduler.readers_left(self.dag, needed)
        kept = set(targets) if targets is not None else {n for n in needed if not readers[n]}
        for node_id in scheduler.execution_order(self.dag, needed):
            state = self.states.setdefault(node_id, NodeState())
            if state.status != Status.PENDING:
                continue  # recomputed on demand already
            failed = [u for u in scheduler.upstream(self.dag, node_id)
                      if self.states[u].status in (Status.FAILED, Status.BLOCKED)]
            if failed:
                self._finish(node_id, Status.BLOCKED, 0.0,
                             error=f"not run: upstream node '{failed[0]}' "
                                   f"{self.states[failed[0]].status}")
                continue
            try:
                self._visit(node_id)
            except NodeFailed as failure:
                if failure.node_id != node_id:  # an upstream value had to be recomputed
                    self._finish(node_id, Status.BLOCKED, 0.0,
                                 error=f"not run: upstream node '{failure.node_id}' failed")
            self._release_inputs(node_id, readers, kept)
        return self.states

    def _release_inputs(self, node_id: str, readers: dict[str, int], kept: set[str]) -> None:
        """Let go of the values no node left in this run reads, so the memory cache's
        limit governs what stays in memory (what it evicted is not held here)."""
        for upstream in scheduler.upstream(self.dag, node_id):
            readers[upstream] -= 1
            if readers[upstream] == 0 and upstream not in kept:
                self.values.pop(upstream, None)

    def _visit(self, node_id: str) -> None:
        verdict = self.decide(node_id)
        if verdict.status is not Decision.CACHED:
            self.compute(node_id, reason=verdict.reason)

    def decide(self, node_id: str) -> Verdict:
        """The resolver's verdict on a node whose inputs have run; a cached node is
        finished here (its entry's hashes key the nodes downstream).

        Raises
        ------
        NodeFailed
            its files cannot be read to key it.
        """
        start = time.perf_counter()
        state = self.states[node_id]
        try:
            verdict = self.resolver.resolve(node_id, self._input_hashes(self.graph.nodes[node_id]))
        except OSError as error:
            self._fail(node_id, error, start)
        state.recipe = verdict.recipe
        if verdict.status is Decision.CACHED:
            entry = verdict.entry
            state.hashes, state.warnings, state.files = entry.hashes, entry.warnings, entry.files
            state.stored = entry.stored
            self._finish(node_id, Status.CACHED, time.perf_counter() - start)
        return verdict

    def _input_hashes(self, spec: NodeSpec) -> dict[str, Any]:
        node_type = registry.get(spec.type)
        hashes: dict[str, Any] = {}
        for port, ref in spec.input_refs():
            upstream = self.graph.nodes[ref.node]
            out = ref.port or registry.get(upstream.type).default_output()
            digest = self.states[ref.node].hashes[out]
            if node_type.inputs[port].many:
                hashes.setdefault(port, []).append(digest)
            else:
                hashes[port] = digest
        return hashes

    # -- values -----------------------------------------------------------------------
    def value(self, node_id: str, port: str | None = None, reader: str = "") -> Any:
        """An output value of a node that has run, loading or recomputing it if needed
        (``reader``, the node that asks, is named in the reason of a recomputation)."""
        spec = self.graph.nodes[node_id]
        port = port or registry.get(spec.type).default_output()
        state = self.states[node_id]
        key = state.recipe.key
        held = self.memory.load(key, state.hashes)  # a read: keeps it ahead in the eviction order
        if node_id in self.values:
            return self.values[node_id][port]
        if held is not None and port in held:
            self.values[node_id] = held
            return held[port]
        entry = Entry(state.hashes, {}, state.files, state.warnings, state.stored)
        if self.disk is not None and self.resolver.kept(node_id, entry, port):
            start = time.perf_counter()
            stored = self.disk.load(key, state.hashes)
            if stored is not None and port in stored:
                self.memory.put(key, Entry(state.hashes, stored, state.files, state.warnings,
                                           state.stored), seconds=time.perf_counter() - start)
                self.values[node_id] = stored
                return stored[port]
        self.compute(node_id, reason=not_kept_reason(reader))
        return self.values[node_id][port]

    def _input_values(self, spec: NodeSpec) -> dict[str, Any]:
        node_type = registry.get(spec.type)
        values: dict[str, Any] = {p: ([] if d.many else None) for p, d in node_type.inputs.items()}
        for port, ref in spec.input_refs():
            value = self.value(ref.node, ref.port, reader=spec.id)
            if node_type.inputs[port].many:
                values[port].append(value)
            else:
                values[port] = value
        return values

    # -- computing --------------------------------------------------------------------
    def compute(self, node_id: str, reason: str = "") -> None:
        """Compute a node, loading (or computing) its input values first; ``reason`` is
        why, as the report gives it.

        Raises
        ------
        NodeFailed
            it, or an upstream node it had to recompute, failed.
        """
        spec = self.graph.nodes[node_id]
        node_type = registry.get(spec.type)
        state = self.states[node_id]
        inputs = self._input_values(spec)  # may recompute upstream nodes first
        self.emit(NodeStarted(node_id, spec.type, reason))
        start = time.perf_counter()
        context = Context(node_id, spec.type, report=lambda done, total, message="":
                          self.emit(NodeProgress(node_id, done, total, message)))
        try:
            result = node_type().compute(context, **inputs,
                                         **compute_params(spec, node_type, self.graph))
            outputs = self._outputs(node_type, result)
            hashes = self._hashes(node_type, outputs, state.recipe.key)
        except Exception as error:  # noqa: BLE001 - every failure is reported on its node
            self._fail(node_id, error, start)
        seconds = time.perf_counter() - start
        entry = Entry(hashes, outputs, self._written_files(node_type, state.recipe),
                      context.warnings)
        if self.disk is not None and cache_policy(spec, node_type) is CachePolicy.DEFAULT:
            entry.stored = self._store(node_type, state.recipe.key, entry, seconds)
        self.memory.put(state.recipe.key, entry, seconds)
        state.hashes, state.warnings, state.files = hashes, context.warnings, entry.files
        state.stored = entry.stored
        self.values[node_id] = outputs
        self._finish(node_id, Status.COMPUTED, time.perf_counter() - start, reason=reason)

    @staticmethod
    def _outputs(node_type: type[Node], result: Any) -> dict[str, Any]:
        if len(node_type.outputs) == 1 and not (
                isinstance(result, dict) and set(result) == set(node_type.outputs)):
            return {node_type.default_output(): result}
        if not isinstance(result, dict) or set(result) != set(node_type.outputs):
            got = sorted(result) if isinstance(result, dict) else type(result).__name__
            raise TypeError(f"compute returned {got}, expected outputs "
                            f"{sorted(node_type.outputs)}")
        return result

    @staticmethod
    def _hashes(node_type: type[Node], outputs: dict[str, Any], key: str) -> dict[str, str]:
        hashes = {}
        for port, value in outputs.items():
            if node_type.outputs[port].memory_only:
                hashes[port] = content_hash(("made-by", key, port))
            else:
                hashes[port] = content_hash(value)
        return hashes

    @staticmethod
    def _written_files(node_type: type[Node], recipe: Recipe) -> dict[str, list[int]]:
        """Size and modification time of every file the node's outputs wrote (all the
        frames of a sequence), so that a later hit can tell they are still these."""
        files = {}
        for name, param in node_type.params.items():
            path = recipe.params.get(name)
            if param.kind != "output_path" or not path:
                continue
            for written in written_files(node_type.written(name, path)):
                stat = os.stat(written)
                files[written] = [stat.st_size, stat.st_mtime_ns]
        return files

    def _store(self, node_type: type[Node], key: str, entry: Entry,
               seconds: float) -> frozenset[str]:
        """Put a computed entry on disk without its ``memory_only`` outputs; the outputs
        stored (none when the folder cannot be written)."""
        storable = {p: v for p, v in entry.values.items()
                    if not node_type.outputs[p].memory_only}
        try:
            return self.disk.put(key, Entry(entry.hashes, storable, entry.files, entry.warnings),
                                 seconds)
        except OSError:
            # A full or vanished cache folder costs a recomputation later, not this run.
            return frozenset()

    # -- outcomes ---------------------------------------------------------------------
    def _fail(self, node_id: str, error: BaseException, start: float) -> NoReturn:
        spec = self.graph.nodes[node_id]
        bad_input = is_input_error(error)
        failure = NodeFailed(node_id, spec.type, error, bad_input)
        self.states[node_id].error = failure
        self._finish(node_id, Status.FAILED, time.perf_counter() - start,
                     error=str(error) or type(error).__name__)
        raise failure from error

    def _finish(self, node_id: str, status: Status, seconds: float, error: str | None = None,
                reason: str = "") -> None:
        state = self.states[node_id]
        state.status, state.seconds, state.reason = status, seconds, reason
        key = state.recipe.key if state.recipe else None
        self.emit(NodeFinished(node_id, self.graph.nodes[node_id].type, status, seconds, key,
                               error, reason, tuple(state.warnings)))

    def records(self) -> dict[str, dict[str, Any]]:
        """Each resolved node's recipe, for a later ``plan`` to explain what changed."""
        return {node_id: state.recipe.record() for node_id, state in self.states.items()
                if state.recipe is not None and state.status in (Status.COMPUTED, Status.CACHED)}

