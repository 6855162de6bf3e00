"""Running a graph on Dask's distributed scheduler, one task per node to compute.

The client walks the graph as the local executor does and asks the same
:class:`~animsynth.runtime.resolver.Resolver` about every node whose inputs
are settled: a *cached* verdict is recorded on the client and nothing is
sent; a *recompute* verdict becomes one Dask task. Independent nodes run at
once on different workers, and the walk goes on as each task returns.

Values never travel through the client: a task gets the recipes and content
hashes of the nodes upstream, and the worker loads the input values from the
disk cache by key (which must therefore be on storage every worker sees) or,
for a value the disk cannot hold, from its own memory or by computing it
there. A task runs the local :class:`~animsynth.runtime.executor.Execution`
code on the worker, so a node computes exactly as it does in a local run,
and its outputs go to the shared disk cache before the task returns.

Memory-only values (factorizations) stay in the worker process that made
them, in a memory cache that outlives tasks. The client remembers which
worker made each and asks Dask to run the nodes that read it there
(``workers=``, with ``allow_other_workers`` so that a lost worker only costs
a recomputation). A task on another worker recomputes the value it lacks, as
a new process does in a local run.

Events: a worker sends ``started`` and ``progress`` events as they happen
(Dask's event topics) and returns its ``finished`` events with the result;
the client hands both to the run's callbacks, so the progress display and
``--report`` read as in a local run.
"""

from __future__ import annotations

import dataclasses
import os
import threading
import time
import uuid
from pathlib import Path
from typing import Any

import networkx as nx

from animsynth.graph import registry
from animsynth.graph.errors import NodeFailed
from animsynth.graph.model import Graph
from animsynth.runtime import scheduler
from animsynth.runtime.cache import DiskCache, MemoryCache, open_disk_cache
from animsynth.runtime.events import Callback, NodeFinished, NodeProgress, NodeStarted, Status
from animsynth.runtime.executor import Execution, NodeState
from animsynth.runtime.memory import keep_freed_memory, prefer_small_pages
from animsynth.runtime.resolver import Decision

TOPIC = "animsynth-events"
WORKER_MEMORY_BYTES = 2 << 30
SETTLED = (Status.COMPUTED, Status.CACHED, Status.FAILED, Status.BLOCKED)


def dask_client(address: str | None, workers: int | None = None):
    """A client of the cluster at ``address``, or of a new local cluster of ``workers``
    processes (one thread each: the nodes' kernels use the cores themselves).

    Raises
    ------
    ImportError
        dask.distributed is not installed.
    OSError
        no scheduler answers at ``address``.
    """
    import dask
    from distributed import Client, LocalCluster

    if address:
        return Client(address, timeout="10s")
    # Dask's nanny sets MALLOC_TRIM_THRESHOLD_ for its workers, which makes glibc hand
    # every large array back at once: monster.json's nodes computed 1.6x slower (10.6 s
    # against 6.75 s of node time). Unset, workers allocate as a local run does. A task
    # runs on a worker's thread, not its main one, and glibc gives such threads arenas
    # of their own that return memory to the system more eagerly than the main heap: one
    # arena (MALLOC_ARENA_MAX=1) took a monster sweep's node time on one worker from
    # 35.2 s to 31.0 s (28.1 s in a local run).
    environ = {"MALLOC_TRIM_THRESHOLD_": None, "MALLOC_ARENA_MAX": 1}
    with dask.config.set({f"distributed.nanny.pre-spawn-environ.{name}": value
                          for name, value in environ.items()}):
        cluster = LocalCluster(n_workers=workers or os.cpu_count() or 1, threads_per_worker=1,
                               processes=True, dashboard_address=":0")
    return Client(cluster)


def close_client(client) -> None:
    """Close a client and, when the client started it, its local cluster."""
    cluster = client.cluster
    client.close()
    if cluster is not None:
        cluster.close()


# -- the worker's side ------------------------------------------------------------------
# One memory cache per worker, whatever the run's disk cache: its keys are recipe keys,
# the same value under every root, and one per root grew without bound on a worker
# that served many runs (the bench's: each on a fresh cache folder).
_worker_memory = MemoryCache(WORKER_MEMORY_BYTES)
_worker_disk: dict[str, DiskCache | None] = {}
PROGRESS_INTERVAL_S = 0.2
_worker_lock = threading.Lock()


def _event_message(run: str, event) -> dict[str, Any]:
    """An event as Dask's event topics carry it (msgpack: plain values only)."""
    return {"run": run, "kind": type(event).__name__, **dataclasses.asdict(event)}


def _event(message: dict[str, Any]):
    kinds = {cls.__name__: cls for cls in (NodeStarted, NodeProgress, NodeFinished)}
    kind = kinds[message["kind"]]
    # Dask adds its own fields (the worker); keep the event's.
    names = {f.name for f in dataclasses.fields(kind)}
    fields = {k: v for k, v in message.items() if k in names}
    if "warnings" in fields:
        fields["warnings"] = tuple(fields["warnings"])
    return kind(**fields)


@dataclasses.dataclass
class TaskResult:
    """What a task sends back: the states of the nodes it computed (the one asked for,
    and any it had to recompute for it), their finished events, and where it ran."""

    states: dict[str, NodeState]
    finished: list[NodeFinished]
    worker: str
    failure: tuple[str, str, bool] | None = None  # node id, message, bad input


def compute_task(graph: Graph, node_id: str, state: NodeState, reason: str,
                 upstream: dict[str, NodeState], cache_root: str, disk_bytes: int,
                 plugins: tuple[str, ...], run: str) -> TaskResult:
    """Compute one node on a Dask worker (see the module docstring): ``state`` holds its
    recipe as the client's resolver made it, ``upstream`` the states of its ancestors."""
    import importlib

    from distributed import get_worker

    for module in plugins:
        importlib.import_module(module)
    prefer_small_pages()  # as the client's session does: huge pages made fresh arrays 2x slower
    keep_freed_memory()
    worker = get_worker()
    with _worker_lock:
        memory = _worker_memory
        disk = _worker_disk.get(cache_root) or open_disk_cache(cache_root, disk_bytes)
        _worker_disk[cache_root] = disk
    finished: list[NodeFinished] = []
    last_progress = [0.0]

    def forward(event) -> None:
        if isinstance(event, NodeFinished):
            finished.append(event)
            return
        if isinstance(event, NodeProgress):
            # Every message goes through the scheduler; the display redraws at 10 Hz anyway.
            now = time.monotonic()
            if now - last_progress[0] < PROGRESS_INTERVAL_S:
                return
            last_progress[0] = now
        worker.log_event(TOPIC, _event_message(run, event))

    execution = Execution(graph, memory, disk, [forward])
    execution.states.update({n: dataclasses.replace(s) for n, s in upstream.items()})
    execution.states[node_id] = dataclasses.replace(state)
    memory.start_run()
    failure = None
    try:
        execution.compute(node_id, reason)
    except Exception as error:  # noqa: BLE001 - a NodeFailed names its node
        failed = getattr(error, "node_id", node_id)
        failure = (failed, str(getattr(error, "error", error)) or type(error).__name__,
                   bool(getattr(error, "bad_input", False)))
    ran = {node_id} | {event.node_id for event in finished}
    changed = {n: dataclasses.replace(execution.states[n], error=None) for n in ran
               if n in execution.states}
    return TaskResult(changed, finished, worker.address, failure)


# -- the client's side ------------------------------------------------------------------
class DaskExecution(Execution):
    """A run whose computations are Dask tasks; the walk and the verdicts stay here.

    :func:`run_together` drives one or several of them (the variants of a
    sweep) in one loop; a recipe key already being computed for another of
    them is waited for, not submitted again, and is a cache hit here.

    Parameters
    ----------
    client : a ``distributed.Client``
    plugins : the modules that register node types, imported by every task
    """

    def __init__(self, graph: Graph, memory: MemoryCache, disk: DiskCache,
                 callbacks: list[Callback], record: dict[str, Any] | None = None, *,
                 client, plugins: tuple[str, ...]) -> None:
        super().__init__(graph, memory, disk, callbacks, record)
        self.client = client
        self.plugins = plugins
        # The workers may run in another working folder: relative paths resolved here.
        self.remote_graph = graph.copy()
        self.remote_graph.base_dir = Path(graph.base_dir).resolve()
        self.shared: dict[str, Any] = {}  # recipe key -> future, shared by run_together
        self.run_id = uuid.uuid4().hex
        self.made_on: dict[str, str] = {}  # node -> the worker that computed it (holds it)
        self.made_again: list[str] = []  # settled nodes a task had to compute once more
        self.running: dict[Any, str] = {}  # future -> node id
        self.submitted: set[Any] = set()  # the futures this run submitted itself
        self.order: list[str] = []

    def run(self, targets: list[str] | None = None) -> dict[str, NodeState]:
        run_together([self], targets)
        return self.states

    def begin(self, targets: list[str] | None) -> None:
        self.order = list(scheduler.execution_order(self.dag, scheduler.needed_nodes(self.dag,
                                                                                   targets)))
        for node_id in self.order:
            self.states.setdefault(node_id, NodeState())

    def live_event(self, message: dict[str, Any]) -> None:
        if message.get("run") == self.run_id:
            self.emit(_event(message))

    def settle(self) -> None:
        """Decide every node whose inputs are settled; submit (or join) those to compute."""
        progress = True
        while progress:
            progress = False
            busy = set(self.running.values())
            for node_id in self.order:
                if self.states[node_id].status != Status.PENDING or node_id in busy:
                    continue
                upstream = scheduler.upstream(self.dag, node_id)
                if any(self.states[u].status not in SETTLED for u in upstream):
                    continue
                progress = True
                self._decide(node_id, upstream)
                busy = set(self.running.values())

    def _decide(self, node_id: str, upstream: list[str]) -> None:
        failed = [u for u in upstream if self.states[u].status in (Status.FAILED, Status.BLOCKED)]
        if failed:
            self._finish(node_id, Status.BLOCKED, 0.0, error=f"not run: upstream node '{failed[0]}' "
                                                        f"{self.states[failed[0]].status}")
            return
        try:
            verdict = self.decide(node_id)
        except NodeFailed:
            return  # recorded as failed; the nodes below it are blocked in turn
        if verdict.status is Decision.CACHED:
            return
        future = self.shared.get(verdict.recipe.key)
        if future is None:
            future = self._submit(node_id, verdict.reason)
            self.shared[verdict.recipe.key] = future
            self.submitted.add(future)
        self.running[future] = node_id

    def _submit(self, node_id: str, reason: str):
        ancestors = nx.ancestors(self.dag, node_id)
        upstream = {n: self.states[n] for n in ancestors}
        holders = self._placement(node_id)
        return self.client.submit(
            compute_task, self.remote_graph, node_id, self.states[node_id], reason, upstream,
            str(self.disk.root.resolve()),
            self.disk.max_bytes, self.plugins, self.run_id,
            key=f"animsynth-{node_id}-{uuid.uuid4().hex[:8]}", pure=False, retries=1,
            workers=holders or None, allow_other_workers=bool(holders))

    def _placement(self, node_id: str) -> list[str]:
        """Where a node should run: on the worker holding a memory-only value it needs
        (it cannot be loaded elsewhere), else where most of its inputs were computed
        (in that worker's memory, no disk read); anywhere when none is known."""
        inputs = scheduler.upstream(self.dag, node_id)
        needed = [n for n in inputs if n in self.made_on and _memory_only(self.graph, n)]
        if needed:
            return [self.made_on[needed[0]]]
        held = [self.made_on[n] for n in inputs if n in self.made_on]
        return [max(set(held), key=held.count)] if held else []

    def collect(self, future) -> None:
        """Take in a finished task: the node's state, those it recomputed, its events."""
        node_id = self.running.pop(future)
        try:
            result: TaskResult = future.result()
        except Exception as error:  # noqa: BLE001 - a lost worker, after Dask's retry
            message = (f"the Dask worker computing it was lost ({type(error).__name__}: "
                       f"{error}); the cache is intact, run again to go on")
            # Not a bug of animsynth's: reported like bad input, without a traceback.
            self.states[node_id].error = NodeFailed(node_id, self.graph.nodes[node_id].type,
                                                    RemoteError(message), True)
            self._finish(node_id, Status.FAILED, 0.0, error=message)
            return
        if future not in self.submitted:
            self._joined(node_id, result)
            return
        for other, state in result.states.items():
            if other != node_id and self.states[other].status in (Status.CACHED, Status.COMPUTED):
                self.made_again.append(other)  # a value its worker lacked (memory-only)
            self.states[other] = state
            if state.status == Status.COMPUTED:
                self.made_on[other] = result.worker
        for event in result.finished:
            self.emit(event)
        if result.failure is not None:
            failed, message, bad_input = result.failure
            if self.states[failed].status != Status.FAILED:  # it failed before it started
                self._finish(failed, Status.FAILED, 0.0, error=message)
            self.states[failed].error = NodeFailed(failed, self.graph.nodes[failed].type,
                                                   RemoteError(message), bad_input)
            if failed != node_id:
                self._finish(node_id, Status.BLOCKED, 0.0,
                             error=f"not run: upstream node '{failed}' failed")

    def _joined(self, node_id: str, result: TaskResult) -> None:
        """Another run of the loop computed this recipe: a cache hit here."""
        theirs = next((s for s in result.states.values()
                       if s.recipe is not None and s.recipe.key == self.states[node_id].recipe.key),
                      None)
        if result.failure is not None or theirs is None or theirs.status != Status.COMPUTED:
            reason = result.failure[1] if result.failure else "it did not compute"
            message = f"the same recipe failed for another variant: {reason}"
            bad_input = result.failure[2] if result.failure else True
            self.states[node_id].error = NodeFailed(node_id, self.graph.nodes[node_id].type,
                                                    RemoteError(message), bad_input)
            self._finish(node_id, Status.FAILED, 0.0, error=message)
            return
        state = self.states[node_id]
        state.hashes, state.warnings, state.files = theirs.hashes, theirs.warnings, theirs.files
        state.stored = theirs.stored
        self.made_on.setdefault(node_id, result.worker)
        self._finish(node_id, Status.CACHED, 0.0, reason="computed for another variant")


@dataclasses.dataclass
class DaskBackend:
    """Makes Dask executions for a :class:`~animsynth.runtime.session.Session`
    (its ``backend``): every run of the session computes on ``client``'s cluster."""

    client: Any
    plugins: tuple[str, ...]

    def __call__(self, graph: Graph, memory: MemoryCache, disk: DiskCache | None,
                 callbacks: list[Callback], record: dict[str, Any] | None = None) -> DaskExecution:
        if disk is None:
            raise ValueError("a Dask run needs a disk cache its workers share; give a cache "
                             "folder on storage every worker sees")
        return DaskExecution(graph, memory, disk, callbacks, record, client=self.client,
                             plugins=self.plugins)


def run_together(executions: list[DaskExecution],
                 targets: list[str] | None = None) -> list[float]:
    """Run several Dask executions on one client in one loop (see :class:`DaskExecution`);
    Ctrl-C cancels every outstanding task. Returns the seconds each took to finish."""

    from distributed import wait

    if not executions:
        return []
    start = time.perf_counter()
    seconds: dict[int, float] = {}
    client = executions[0].client
    shared: dict[str, Any] = {}
    for execution in executions:
        execution.shared = shared
        execution.begin(targets)

    def live(event: tuple[float, Any]) -> None:
        message = event[1]
        if isinstance(message, dict):
            for execution in executions:
                execution.live_event(message)

    client.subscribe_topic(TOPIC, live)
    try:
        while True:
            for execution in executions:
                execution.settle()
            futures = {f for execution in executions for f in execution.running}
            if not futures:
                break
            for index, execution in enumerate(executions):
                if not execution.running and index not in seconds:
                    seconds[index] = time.perf_counter() - start
            done, _ = wait(list(futures), return_when="FIRST_COMPLETED")
            for execution in executions:
                for future in [f for f in execution.running if f in done]:
                    execution.collect(future)
    except BaseException:
        client.cancel([f for execution in executions for f in execution.running])
        raise
    finally:
        client.unsubscribe_topic(TOPIC)
    end = time.perf_counter() - start
    return [seconds.get(index, end) for index in range(len(executions))]


class RemoteError(Exception):
    """A node's error as its worker reported it."""


def _memory_only(graph: Graph, node_id: str) -> bool:
    return any(out.memory_only for out in registry.get(graph.nodes[node_id].type).outputs.values())
