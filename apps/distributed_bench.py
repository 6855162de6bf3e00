"""``animsynth bench --distributed``: what Dask's workers buy on this machine.

Two figures, each measured in this one process, serial and on Dask side by
side, every run on a fresh disk cache so that nothing is a hit:

- a sweep of eight variants of graphs/monster.json that differ in the
  target creature's seed, so that every variant recomputes its three layers
  (warps, correspondences, partitions, weights, transfer): CPU-bound work with
  nothing shared but the three sources;
- graphs/monster.json itself, once, local and on Dask: three independent
  source chains that a local run computes one after another.

It also counts the memory-only values (factorizations) that a task had to
make again because its worker did not hold them: the co-location of their
readers on the worker that made them should keep that at zero.
"""

from __future__ import annotations

import json
import statistics
import tempfile
import time
from pathlib import Path

VARIANTS = 8


def monster_document() -> dict:
    from animsynth.runtime.cli import DEMO_GRAPH

    return json.loads(DEMO_GRAPH.read_text())


def sweep_files(folder: Path) -> tuple[Path, Path]:
    """monster.json saving only its animation (out/{variant}.npz), and the seed sweep."""
    graph = monster_document()
    for node_id in [n for n, node in graph["nodes"].items() if "path" in node.get("params", {})]:
        if node_id != "save_npz":
            del graph["nodes"][node_id]
    graph["nodes"]["save_npz"]["params"]["path"] = "out/{variant}.npz"
    (folder / "g.json").write_text(json.dumps(graph))
    sweep = {"variants": {f"seed{i}": {"monster.seed": i + 1} for i in range(VARIANTS)}}
    (folder / "s.json").write_text(json.dumps(sweep))
    return folder / "g.json", folder / "s.json"


def timed_sweep(folder: Path, backend) -> tuple[float, list]:
    """Seconds of one sweep on a fresh cache, and the Dask executions (none serially)."""
    from animsynth.graph.fileformat import load_graph
    from animsynth.runtime.distributed import run_together
    from animsynth.runtime.session import Session
    from animsynth.runtime.sweep import read_sweep, run_variants

    graph_path, sweep_path = sweep_files(folder)
    session = Session(load_graph(graph_path), cache_dir=folder / "cache", backend=backend)
    executions: list = []

    def together(runs: list) -> list[float]:
        executions.extend(runs)
        return run_together(runs)

    start = time.perf_counter()
    results = run_variants(graph_path, read_sweep(sweep_path), session,
                           together=together if backend is not None else None)
    seconds = time.perf_counter() - start
    failed = [r for r in results if not r.ok]
    if failed:
        raise RuntimeError(f"variant {failed[0].name} failed: {failed[0].error}")
    return seconds, executions


def timed_monster(folder: Path, backend) -> tuple[float, list[str]]:
    from animsynth.graph.fileformat import load_graph
    from animsynth.runtime.session import Session

    path = folder / "monster.json"
    path.write_text(json.dumps(monster_document()))
    session = Session(load_graph(path), cache_dir=folder / "cache", backend=backend)
    start = time.perf_counter()
    execution, recorder = session.start()
    execution.run()
    result = session.finish(execution, recorder)
    if not result.ok:
        raise RuntimeError(str(result.failures[0]))
    return time.perf_counter() - start, list(getattr(execution, "made_again", []))


def run_distributed_bench(workers: int, repeats: int, json_path: str | None) -> int:
    """Measure and print the figures of the module docstring; ``repeats`` of each."""
    from animsynth.runtime.cli import load_plugins, plugin_modules
    from animsynth.runtime.distributed import DaskBackend, close_client, dask_client

    load_plugins()
    client = dask_client(None, workers)
    backend = DaskBackend(client, plugin_modules())
    figures: dict[str, list] = {"sweep_serial_s": [], "sweep_dask_s": [], "monster_local_s": [],
                                "monster_dask_s": [], "made_again": []}
    try:
        for _ in range(repeats):
            with tempfile.TemporaryDirectory() as a, tempfile.TemporaryDirectory() as b:
                figures["sweep_serial_s"].append(timed_sweep(Path(a), None)[0])
                seconds, executions = timed_sweep(Path(b), backend)
                figures["sweep_dask_s"].append(seconds)
                figures["made_again"] += [n for e in executions for n in e.made_again]
            with tempfile.TemporaryDirectory() as a, tempfile.TemporaryDirectory() as b:
                figures["monster_local_s"].append(timed_monster(Path(a), None)[0])
                seconds, made_again = timed_monster(Path(b), backend)
                figures["monster_dask_s"].append(seconds)
                figures["made_again"] += made_again
    finally:
        close_client(client)
    median = {k: statistics.median(v) for k, v in figures.items() if k != "made_again"}
    speedups = [s / d for s, d in zip(figures["sweep_serial_s"], figures["sweep_dask_s"])]
    print(f"sweep of {VARIANTS} monster variants: serial {median['sweep_serial_s']:.1f} s, "
          f"Dask with {workers} workers {median['sweep_dask_s']:.1f} s, speedup "
          f"{statistics.median(speedups):.2f}x (per run: "
          f"{', '.join(f'{s:.2f}' for s in speedups)})")
    print(f"graphs/monster.json: local {median['monster_local_s']:.1f} s, Dask "
          f"{median['monster_dask_s']:.1f} s")
    print(f"memory-only values made again on another worker: {len(figures['made_again'])}")
    if json_path:
        Path(json_path).write_text(json.dumps({"workers": workers, **figures,
                                               "speedups": speedups}, indent=2) + "\n")
    return 0
