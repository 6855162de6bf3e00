"""Sweeps: one graph run as many variants, each a set of parameter overrides.

A sweep file names the variants::

    {"variants": {"low":  {"legs_partition.gamma": 0.06},
                  "high": {"legs_partition.gamma": 0.12}},
     "grid": {"legs.start": [0, 10], "legs.speed": [1.0, 1.5]}}

``variants`` lists them by name; ``grid`` is the product of value lists,
each combination a variant named by its values (``start=0,speed=1.5``).
Both may be given; names must differ. A variant's values are applied as
``--set`` values are, so a bad one is reported as that variant's problem,
located at the override, and the other variants still run. Output paths may
contain ``{variant}``, replaced by the variant's name; an output path
without it that two variants would both write is refused before anything
runs.

Variants share the caches: a node with the same recipe in several variants
(the warp, when only a scribble differs) is computed once, by whichever
variant reaches it first, and is a cache hit for the others. This module
only reads sweep files and makes each variant's overrides; running them is
the local session's or the Dask backend's business.
"""

from __future__ import annotations

import itertools
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from animsynth.graph import registry
from animsynth.graph.errors import GraphError, Problem
from animsynth.graph.model import Graph

MAX_VARIANTS = 10_000
MAX_SWEEP_BYTES = 16 << 20
PLACEHOLDER = "{variant}"


@dataclass(frozen=True)
class Variant:
    """One variant of a sweep: its name and its overrides, ``"node.param"`` -> value."""

    name: str
    sets: dict[str, Any]

    def overrides(self) -> list[tuple[str, str, Any]]:
        """The overrides as ``(node, param, value)``, the form ``load_graph`` takes."""
        return [(*target.split(".", 1), value) for target, value in self.sets.items()]


def read_sweep(path: str | Path) -> list[Variant]:
    """The variants of a sweep file, in file order (``variants`` first, then ``grid``).

    Raises
    ------
    GraphError
        the file cannot be read, is not JSON of the form above, names an
        override that is not ``node.param``, repeats a name, or has no variant.
    """
    path = Path(path)
    try:
        with open(path, "rb") as handle:
            data = handle.read(MAX_SWEEP_BYTES + 1)
        if len(data) > MAX_SWEEP_BYTES:
            raise _problem(path, "(file)", f"larger than {MAX_SWEEP_BYTES >> 20} MB")
        document = json.loads(data.decode("utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError, RecursionError) as error:
        raise _problem(path, "(file)", f"cannot read: {error}") from None
    if not isinstance(document, dict) or not set(document) <= {"variants", "grid"} or not document:
        raise _problem(path, "(file)", 'expected {"variants": {NAME: {"node.param": value}}} '
                       'and/or {"grid": {"node.param": [values]}}')
    variants = _named(path, document.get("variants", {})) + _grid(path, document.get("grid", {}))
    names = [v.name for v in variants]
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise _problem(path, "variants", f"the name {twice[0]!r} is used twice")
    if not variants:
        raise _problem(path, "(file)", "no variant to run")
    return variants


def _problem(path: Path, where: str, message: str) -> GraphError:
    return GraphError([Problem(where, message)], str(path))


def _check_sets(path: Path, where: str, sets: Any) -> dict[str, Any]:
    if not isinstance(sets, dict):
        raise _problem(path, where, 'expected an object {"node.param": value, ...}')
    for target in sets:
        node, dot, param = target.partition(".")
        if not (node and dot and param):
            raise _problem(path, f"{where}.{target}", "expected NODE.PARAM, e.g. legs.start")
    return dict(sets)


def _named(path: Path, variants: Any) -> list[Variant]:
    if not isinstance(variants, dict):
        raise _problem(path, "variants", 'expected an object {NAME: {"node.param": value}}')
    if len(variants) > MAX_VARIANTS:
        raise _problem(path, "variants", f"more than {MAX_VARIANTS} variants")
    result = []
    for name, sets in variants.items():
        if not name or len(name) > 200 or any(c in name for c in "/\\\0"):
            raise _problem(path, f"variants.{name}", "a variant's name must be 1 to 200 "
                           "characters without slashes (it may become part of a file name)")
        result.append(Variant(name, _check_sets(path, f"variants.{name}", sets)))
    return result


def _grid(path: Path, grid: Any) -> list[Variant]:
    sets = _check_sets(path, "grid", grid)
    for target, values in sets.items():
        if not isinstance(values, list) or not values:
            raise _problem(path, f"grid.{target}", "expected a non-empty list of values")
    if not sets:
        return []
    if math.prod(len(values) for values in sets.values()) > MAX_VARIANTS:
        raise _problem(path, "grid", f"the product has more than {MAX_VARIANTS} variants")
    targets = list(sets)
    variants = []
    for combination in itertools.product(*(range(len(sets[t])) for t in targets)):
        chosen = {t: sets[t][i] for t, i in zip(targets, combination)}
        name = ",".join(f"{t.split('.', 1)[1]}={_short(sets[t][i], i)}"
                        for t, i in zip(targets, combination))
        variants.append(Variant(name, chosen))
    return variants


def _short(value: Any, index: int) -> str:
    """A value as it reads in a variant's name: itself if short and scalar, else its index."""
    if isinstance(value, (bool, int, float, str)) and len(str(value)) <= 24 and "/" not in str(value):
        return str(value)
    return f"#{index}"


def output_params(graph: Graph) -> list[tuple[str, str, str]]:
    """``(node, param, path)`` of every output path the graph writes."""
    found = []
    for node_id, spec in graph.nodes.items():
        node_type = registry.get(spec.type)
        for name, param in node_type.params.items():
            value = spec.params.get(name)
            if param.kind == "output_path" and isinstance(value, str) and value:
                found.append((node_id, name, value))
    return found


def variant_overrides(graph: Graph, variant: Variant) -> list[tuple[str, str, Any]]:
    """The overrides that make ``variant`` of ``graph``: its own, then ``{variant}`` in
    every output path replaced by its name (a path the variant sets itself included)."""
    overrides = variant.overrides()
    given = {(node, param): value for node, param, value in overrides}
    for node, param, path in output_params(graph):
        path = given.get((node, param), path)
        if isinstance(path, str) and PLACEHOLDER in path:
            given[(node, param)] = path.replace(PLACEHOLDER, variant.name)
    return [(node, param, value) for (node, param), value in given.items()]


def shared_outputs(graph: Graph, variants: list[Variant]) -> list[Problem]:
    """The output paths that several variants would write (no ``{variant}`` in them)."""
    writers: dict[str, list[str]] = {}
    for variant in variants:
        written = {(n, p): v for n, p, v in variant_overrides(graph, variant)}
        for node, param, path in output_params(graph):
            final = written.get((node, param), path)
            writers.setdefault(str(final), []).append(variant.name)
    return [Problem(f"{path}", f"variants {names[0]!r} and {names[1]!r} would both write "
                    f"this file; put {PLACEHOLDER} in the path")
            for path, names in writers.items() if len(names) > 1]


@dataclass
class VariantResult:
    """How one variant of a sweep went."""

    name: str
    ok: bool
    seconds: float
    files: list[str]
    report: dict | None  # the ``--report`` records of its run, None when it did not run
    error: str | None = None

    def record(self) -> dict[str, Any]:
        return {"name": self.name, "status": "ok" if self.ok else "failed",
                "seconds": round(self.seconds, 3), "files": self.files,
                **({"error": self.error} if self.error else {}),
                "nodes": (self.report or {}).get("nodes", [])}


def run_variants(path: str | Path, variants: list[Variant], session, callbacks=(),
                 together=None) -> list[VariantResult]:
    """Run every variant of the graph file ``path`` on ``session``'s caches and backend.

    Each variant is loaded with its overrides (a bad one fails that variant
    alone, with the located message) and run in a session forked from
    ``session``; with ``together`` (:func:`animsynth.runtime.distributed.run_together`)
    their executions are driven in one loop, otherwise one after another.

    Raises
    ------
    GraphError
        two variants would write one output file; nothing runs.
    """
    import time

    from animsynth.graph.fileformat import load_graph

    base = load_graph(path)
    clashes = shared_outputs(base, variants)
    if clashes:
        raise GraphError(clashes, str(path))
    results: dict[str, VariantResult] = {}
    forks = {}
    for variant in variants:
        try:
            graph = load_graph(path, variant_overrides(base, variant))
        except GraphError as error:
            results[variant.name] = VariantResult(variant.name, False, 0.0, [], None,
                                                  "; ".join(str(p) for p in error.problems))
            continue
        forks[variant.name] = session.fork(graph, f"{Path(path).resolve()}#{variant.name}")
    if together is not None and forks:
        started = {name: fork.start(callbacks) for name, fork in forks.items()}
        seconds = together([execution for execution, _ in started.values()])
        for (name, (execution, recorder)), spent in zip(started.items(), seconds):
            results[name] = _result(name, forks[name], forks[name].finish(execution, recorder),
                                    spent)
    else:
        for name, fork in forks.items():
            start = time.perf_counter()
            result = fork.run(callbacks=callbacks)
            results[name] = _result(name, fork, result, time.perf_counter() - start)
    return [results[v.name] for v in variants]


def _result(name: str, session, result, seconds: float) -> VariantResult:
    files = [str(session.graph.resolve_path(p)) for _, _, p in output_params(session.graph)]
    error = str(result.failures[0]) if result.failures else None
    return VariantResult(name, result.ok, seconds, [f for f in files if Path(f).exists()],
                         result.report, error)


def summary_table(results: list[VariantResult]) -> str:
    """The sweep's summary: a line per variant with its status, seconds and files."""
    width = max([len(r.name) for r in results] + [7])
    lines = [f"{'variant':<{width}}  status  seconds  files"]
    for r in results:
        files = ", ".join(Path(f).name for f in r.files) or "-"
        lines.append(f"{r.name:<{width}}  {'ok' if r.ok else 'FAILED':<6}  {r.seconds:7.2f}  {files}")
        if r.error:
            lines.append(f"{'':<{width}}  {r.error}")
    failed = sum(not r.ok for r in results)
    lines.append(f"{len(results) - failed} of {len(results)} variants ok")
    return "\n".join(lines)
