"""``animsynth bench --distributed``: what Dask's workers buy on this machine.

Three figures, each measured in this one process, serial and on Dask side by
side, every run on a fresh disk cache so that nothing is a hit:

- the CPU-bound sweep: graphs/horse-camel.json on Sumner's meshes with eight
  marker weights of the warp (w of Eq. 2), a sweep a user runs to choose it;
  every variant recomputes the warp (a sparse factorization and the surface
  fit), the correspondence and the transfer, and shares the horse's gradients;
- a sweep of eight variants of graphs/monster.json that differ in the target
  creature's seed, so that every variant recomputes its three layers. Its
  kernels stream large arrays and write 1.6 GB to the disk cache, so two
  workers contend for memory and disk: two plain local runs side by side
  each take 1.24-1.29x as long as one alone on the bench's machine, where two
  horse->camel runs take 1.1x;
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


def monster_sweep(folder: Path, data: Path) -> tuple[Path, Path]:
    """monster.json saving only its animation (out/{variant}.npz), and the seed sweep."""
    graph = monster_document()
    for node_id in [n for n, node in graph["nodes"].items() if "path" in node.get("params", {})]:
        if node_id != "save_npz":
            del graph["nodes"][node_id]
    graph["nodes"]["save_npz"]["params"]["path"] = "out/{variant}.npz"
    sweep = {"variants": {f"seed{i}": {"monster.seed": i + 1} for i in range(VARIANTS)}}
    return _write_sweep(folder, graph, sweep)


def warp_weight_sweep(folder: Path, data: Path) -> tuple[Path, Path]:
    """horse-camel.json on the shared data, and a grid of eight warp marker weights."""
    from animsynth.runtime.cli import DEMO_GRAPH

    graph = json.loads((DEMO_GRAPH.parent / "horse-camel.json").read_text())
    files = {"source": "horse-camel/horse", "target": "horse-camel/camel/camel-reference.obj",
             "markers": "horse-camel/markers-horse-camel-107.txt"}
    for node_id, relative in files.items():
        graph["nodes"][node_id]["params"]["path"] = str(data / relative)
    graph["nodes"]["out"]["params"]["path"] = "out/{variant}.npz"
    sweep = {"grid": {"warp.weight": [1e3, 2e3, 5e3, 1e4, 2e4, 5e4, 1e5, 2e5][:VARIANTS]}}
    return _write_sweep(folder, graph, sweep)


def _write_sweep(folder: Path, graph: dict, sweep: dict) -> tuple[Path, Path]:
    (folder / "g.json").write_text(json.dumps(graph))
    (folder / "s.json").write_text(json.dumps(sweep))
    return folder / "g.json", folder / "s.json"


def timed_sweep(folder: Path, files: tuple[Path, Path], backend) -> tuple[float, list]:
    """Seconds of one sweep on a fresh cache, and the Dask executions (none serially)."""
    from animsynth.graph.fileformat import load_graph
    from animsynth.runtime.distributed import run_together
    from animsynth.runtime.session import Session
    from animsynth.runtime.sweep import read_sweep, run_variants

    graph_path, sweep_path = files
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


def run_distributed_bench(workers: int, repeats: int, data: Path, json_path: str | None) -> int:
    """Measure and print the figures of the module docstring; ``repeats`` of each."""
    from animsynth.runtime.cli import load_plugins, plugin_modules
    from animsynth.runtime.distributed import DaskBackend, close_client, dask_client

    load_plugins()
    client = dask_client(None, workers)
    backend = DaskBackend(client, plugin_modules())
    sweeps = {"warp": warp_weight_sweep, "monster": monster_sweep}
    figures: dict[str, list] = {f"{name}_sweep_{how}_s": [] for name in sweeps
                                for how in ("serial", "dask")}
    figures.update(monster_local_s=[], monster_dask_s=[], made_again=[])
    try:
        for _ in range(repeats):
            for name, make in sweeps.items():
                with tempfile.TemporaryDirectory() as a, tempfile.TemporaryDirectory() as b:
                    serial = timed_sweep(Path(a), make(Path(a), data), None)[0]
                    seconds, executions = timed_sweep(Path(b), make(Path(b), data), backend)
                figures[f"{name}_sweep_serial_s"].append(serial)
                figures[f"{name}_sweep_dask_s"].append(seconds)
                figures["made_again"] += [n for e in executions for n in e.made_again]
            with tempfile.TemporaryDirectory() as a, tempfile.TemporaryDirectory() as b:
                figures["monster_local_s"].append(timed_monster(Path(a), None)[0])
                seconds, made_again = timed_monster(Path(b), backend)
                figures["monster_dask_s"].append(seconds)
                figures["made_again"] += made_again
    finally:
        close_client(client)
    median = {k: statistics.median(v) for k, v in figures.items() if k != "made_again"}
    titles = {"warp": f"horse->camel, {VARIANTS} warp weights (CPU-bound)",
              "monster": f"monster.json, {VARIANTS} seeds (memory- and disk-bound)"}
    speedups = {}
    for name, title in titles.items():
        serial, dask = figures[f"{name}_sweep_serial_s"], figures[f"{name}_sweep_dask_s"]
        speedups[name] = [s / d for s, d in zip(serial, dask)]
        print(f"sweep of {title}: serial {statistics.median(serial):.1f} s, Dask with "
              f"{workers} workers {statistics.median(dask):.1f} s, speedup "
              f"{statistics.median(speedups[name]):.2f}x (per run: "
              f"{', '.join(f'{s:.2f}' for s in speedups[name])})")
    print(f"graphs/monster.json: local {median['monster_local_s']:.1f} s, Dask "
          f"{median['monster_dask_s']:.1f} s")
    print(f"memory-only values made again on another worker: {len(figures['made_again'])}")
    if json_path:
        Path(json_path).write_text(json.dumps({"workers": workers, **figures,
                                               "speedups": speedups}, indent=2) + "\n")
    return 0
