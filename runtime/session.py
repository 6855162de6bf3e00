"""Sessions: a graph plus the caches that outlive one run.

A :class:`Session` is what a script, the CLI and an interactive tool hold:
change a parameter, run again, and only what is downstream of the change
computes, because the memory cache (factorizations included) stays between
runs and the disk cache between processes.

>>> import animsynth.nodes.steps                              # fills the catalog
>>> from animsynth.graph import Graph
>>> g = Graph()
>>> bird = g.add("bird", "creature", kind="bird", triangles=2000, frames=2)
>>> big = g.add("big", "transform", mesh=bird["mesh"], scale=[2.0, 2.0, 2.0])
>>> session = Session(g, cache_dir=False)
>>> session.run().statuses
{'bird': 'computed', 'big': 'computed'}
>>> session.set("big", "scale", [3.0, 3.0, 3.0])
>>> session.run().statuses                                     # only what the change reaches
{'bird': 'cached', 'big': 'computed'}
>>> session.plan()[1].reason
'same recipe as a cached run'

:func:`plan` answers "what would run, and why" without computing
anything, by comparing each node's recipe with the one recorded at the
graph's last run (:mod:`animsynth.runtime.records`, beside the disk cache).
"""

from __future__ import annotations

import copy
import os
import warnings
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from animsynth.graph import registry
from animsynth.graph.errors import GraphError, NodeFailed
from animsynth.graph.hashing import content_hash
from animsynth.graph.model import Graph, NodeSpec, OutputRef
from animsynth.graph.validate import graph_problems
from animsynth.runtime import scheduler
from animsynth.runtime.cache import DiskCache, MemoryCache, Store, open_disk_cache
from animsynth.runtime.events import Callback, RunRecorder, Status
from animsynth.runtime.executor import Execution, NodeState
from animsynth.runtime.memory import keep_freed_memory, prefer_small_pages
from animsynth.runtime.records import RunRecords
from animsynth.runtime.resolver import Decision, Resolver, not_kept_reason

Backend = Callable[..., Execution]
"""Makes a run's execution from (graph, memory, disk, callbacks, record)."""

def default_cache_dir() -> Path | None:
    """``$ANIMSYNTH_CACHE``, else the per-user cache folder of this platform; None when
    there is no home folder to put it in."""
    if os.environ.get("ANIMSYNTH_CACHE"):
        return Path(os.environ["ANIMSYNTH_CACHE"])
    import platformdirs

    try:
        return Path(platformdirs.user_cache_dir("animsynth"))
    except (RuntimeError, KeyError, OSError):
        return None  # no home folder: the session caches in memory only, with a warning


class RunResult:
    """The outcome of one run: a status per node, values by ``"node"`` or ``"node.port"``."""

    def __init__(self, execution: Execution, recorder: RunRecorder) -> None:
        self._execution = execution
        self.states: dict[str, NodeState] = execution.states
        self.report = recorder.report()

    @property
    def statuses(self) -> dict[str, Status]:
        return {node: state.status for node, state in self.states.items()}

    @property
    def failures(self) -> list[NodeFailed]:
        return [s.error for s in self.states.values() if s.error is not None]

    @property
    def ok(self) -> bool:
        return all(s.status in (Status.COMPUTED, Status.CACHED) for s in self.states.values())

    def __getitem__(self, reference: str) -> Any:
        ref = OutputRef.parse(reference)
        state = self.states.get(ref.node)
        if state is None or state.status not in (Status.COMPUTED, Status.CACHED):
            status = "not part of this run" if state is None else state.status
            raise KeyError(f"no value for {reference!r}: the node is {status}")
        return self._execution.value(ref.node, ref.port)


class Session:
    """A graph with a memory cache kept across runs and an optional disk cache.

    Parameters
    ----------
    graph : the graph to run; edit it through :meth:`set` or directly.
    cache_dir : folder of the disk cache; None for :func:`default_cache_dir`,
        False for no disk cache.
    memory_bytes, disk_bytes : size limits of the two caches.
    callbacks : called with every event of every run.
    name : identifies the graph in the run records kept beside the disk cache
        (used by ``plan``); by default the graph's folder.
    backend : makes each run's execution: the local
        :class:`~animsynth.runtime.executor.Execution` by default, or
        :class:`~animsynth.runtime.distributed.DaskBackend`.
    """

    def __init__(self, graph: Graph, cache_dir: str | Path | None | bool = None,
                 memory_bytes: int = 1 << 30, disk_bytes: int = 10 << 30,
                 callbacks: Iterable[Callback] = (), name: str | None = None,
                 backend: Backend | None = None) -> None:
        prefer_small_pages()
        keep_freed_memory()
        self.graph = graph
        self.backend: Backend = backend or Execution
        self.memory = MemoryCache(memory_bytes)
        root = None if cache_dir is False else cache_dir or default_cache_dir()
        if cache_dir is not False and root is None:
            warnings.warn("no home folder for the per-user cache; caching in memory only "
                          "(set ANIMSYNTH_CACHE or --cache DIR to keep results)", RuntimeWarning,
                          stacklevel=2)
        self.disk: DiskCache | None = None if root is None else open_disk_cache(root, disk_bytes)
        self.records = None if self.disk is None else RunRecords(self.disk.root)
        self.callbacks = list(callbacks)
        self.name = content_hash(name or str(Path(graph.base_dir).resolve()))
        self._record: dict[str, Any] = self.records.read(self.name) if self.records else {}

    def set(self, node_id: str, param: str, value: Any) -> None:
        """Set a parameter of a node (checked at once; see :meth:`Graph.set`)."""
        self.graph.set(node_id, param, value)

    def run(self, targets: list[str] | None = None,
            callbacks: Iterable[Callback] = ()) -> RunResult:
        """Run the nodes ``targets`` need (all when None); failures are in the result.

        Raises
        ------
        GraphError
            the graph is invalid; nothing runs.
        """
        execution, recorder = self.start(callbacks)
        execution.run(targets)
        return self.finish(execution, recorder)

    def start(self, callbacks: Iterable[Callback] = ()) -> tuple[Execution, RunRecorder]:
        """The execution of a run, not started, and its recorder; :meth:`run` is
        ``start``, ``execution.run(targets)``, :meth:`finish` (a sweep interleaves them).

        Raises
        ------
        GraphError
            the graph is invalid.
        """
        problems = graph_problems(self.graph)
        if problems:
            raise GraphError(problems)
        recorder = RunRecorder()
        self.memory.start_run()
        execution = self.backend(self.graph, self.memory, self.disk,
                                 [recorder, *self.callbacks, *callbacks], self._record)
        return execution, recorder

    def finish(self, execution: Execution, recorder: RunRecorder) -> RunResult:
        """Keep a finished execution's records (for ``plan``) and give its result."""
        self._record.update(execution.records())
        if self.disk is not None and self.records is not None:
            try:
                self.records.write(self.name, self._record)
                self.disk.trim()
            except OSError:
                pass  # the record only serves explanations; the run itself succeeded
        return RunResult(execution, recorder)

    def fork(self, graph: Graph, name: str) -> Session:
        """A session of another graph on this one's caches (memory and disk) and backend:
        the variants of a sweep, which compute what they share once."""
        other = copy.copy(self)
        other.graph, other.name = graph, content_hash(name)
        other._record = self.records.read(other.name) if self.records else {}
        return other

    def plan(self, targets: list[str] | None = None) -> list[PlanItem]:
        """What a run would do, node by node, and why; computes nothing."""
        return plan(self.graph, self.memory, self.disk, self._record, targets)


@dataclass(frozen=True)
class PlanItem:
    """Whether a node would be ``cached``, ``recompute``, or ``depends`` on an upstream
    node that recomputes (it stays cached if that node's output comes out the same)."""

    node_id: str
    type_id: str
    status: Decision
    reason: str
    warnings: tuple[str, ...] = ()


def plan(graph: Graph, memory: Store, disk: Store | None,
         record: dict[str, Any], targets: list[str] | None = None) -> list[PlanItem]:
    """The plan of a run of ``graph`` against these caches (see :class:`PlanItem`): the
    resolver's verdicts, the same a run acts on, without computing anything.

    Raises
    ------
    GraphError
        the graph is invalid.
    """
    problems = graph_problems(graph)
    if problems:
        raise GraphError(problems)
    resolver = Resolver(graph, memory, disk, record)
    dag = graph.dag
    hashes: dict[str, dict[str, str]] = {}
    entries: dict[str, Any] = {}
    items = []
    for node_id in scheduler.execution_order(dag, scheduler.needed_nodes(dag, targets)):
        spec = graph.nodes[node_id]
        unknown = [ref for _, ref in spec.input_refs() if ref.node not in hashes]
        if unknown:
            items.append(PlanItem(node_id, spec.type, Decision.DEPENDS,
                                  f"input from '{unknown[0].node}', which recomputes"))
            continue
        try:
            verdict = resolver.resolve(node_id, _input_hashes(graph, spec, hashes))
        except OSError as error:
            items.append(PlanItem(node_id, spec.type, Decision.RECOMPUTE, f"would fail: {error}"))
            continue
        if verdict.status is Decision.CACHED:
            hashes[node_id], entries[node_id] = verdict.entry.hashes, verdict.entry
            items.append(PlanItem(node_id, spec.type, Decision.CACHED, verdict.reason,
                                  tuple(verdict.entry.warnings)))
        else:
            items.append(PlanItem(node_id, spec.type, Decision.RECOMPUTE, verdict.reason))
    return _recomputed_on_demand(graph, items, entries, resolver)


def _input_hashes(graph: Graph, spec: NodeSpec, hashes: dict[str, dict[str, str]]) -> dict:
    """The content hashes of a node's inputs, by port (lists for ``many`` ports)."""
    node_type = registry.get(spec.type)
    inputs: dict[str, Any] = {}
    for port, ref in spec.input_refs():
        out = ref.port or registry.get(graph.nodes[ref.node].type).default_output()
        if node_type.inputs[port].many:
            inputs.setdefault(port, []).append(hashes[ref.node][out])
        else:
            inputs[port] = hashes[ref.node][out]
    return inputs


def _recomputed_on_demand(graph: Graph, items: list[PlanItem], cached: dict[str, Any],
                          resolver: Resolver) -> list[PlanItem]:
    """The plan with the cached nodes whose values a recomputing node reads but that are
    kept nowhere (memory-only outputs in a new process, say) marked to recompute."""
    by_node = {item.node_id: index for index, item in enumerate(items)}
    # Readers come after what they read, so walking backwards settles each node
    # before the nodes it reads are looked at.
    for reader in reversed(items):  # items changes in place, only at inputs not yet reached
        if reader.status is Decision.CACHED:
            continue
        for _, ref in graph.nodes[reader.node_id].input_refs():
            index = by_node.get(ref.node)
            if index is None or items[index].status is not Decision.CACHED:
                continue
            port = ref.port or registry.get(graph.nodes[ref.node].type).default_output()
            if not resolver.kept(ref.node, cached[ref.node], port):
                items[index] = PlanItem(ref.node, items[index].type_id, Decision.RECOMPUTE,
                                        not_kept_reason(reader.node_id))
    return items
