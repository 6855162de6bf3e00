"""Everything wrong with a graph, found before anything runs.

Validation never stops at the first problem: each check appends
:class:`~animsynth.graph.errors.Problem` records with a location in the
file's terms (``nodes.warp.inputs.source``), so a user fixes a graph in one
pass. The checks are pure functions of the specs and the catalog; the only
outside state they read is whether input files exist.
"""

from __future__ import annotations

import difflib
import glob
import os
from pathlib import Path
from typing import Any

import jsonschema
import networkx as nx

from animsynth.graph import registry
from animsynth.graph.errors import Problem
from animsynth.graph.footprint import (
    Reads,
    Written,
    clashes,
    overlapping,
    reads_of,
    resolved,
    special_file_problem,
)
from animsynth.graph.hashing import input_glob
from animsynth.graph.model import ID_PATTERN, Graph, NodeSpec, OutputRef
from animsynth.graph.node import CachePolicy

SCHEMA: dict[str, Any] = {
    "type": "object",
    "required": ["animsynth", "nodes"],
    "additionalProperties": False,
    "properties": {
        "animsynth": {"const": 1},
        "nodes": {
            "type": "object",
            "additionalProperties": {
                "type": "object",
                "required": ["type"],
                "additionalProperties": False,
                "properties": {
                    "type": {"type": "string"},
                    "params": {"type": "object"},
                    "inputs": {
                        "type": "object",
                        "additionalProperties": {
                            "oneOf": [
                                {"type": "string"},
                                {"type": "array", "items": {"type": "string"}},
                            ]
                        },
                    },
                    "cache": {"enum": CachePolicy.values()},
                },
            },
        },
    },
}


def schema_problems(data: Any) -> list[Problem]:
    """Structural problems of a graph file's JSON, against :data:`SCHEMA`."""
    validator = jsonschema.Draft202012Validator(SCHEMA)
    problems = []
    for error in sorted(validator.iter_errors(data), key=lambda e: list(e.absolute_path)):
        location = ".".join(str(p) for p in error.absolute_path) or "(top level)"
        message = error.message
        if error.validator == "const" and list(error.absolute_path) == ["animsynth"]:
            message = f"unsupported graph format version {error.instance!r}; this animsynth reads 1"
        elif error.validator == "additionalProperties":
            message = message.replace("Additional properties are not allowed", "unknown key")
        problems.append(Problem(location, message))
    return problems


def graph_problems(graph: Graph) -> list[Problem]:
    """Every problem of a graph: each node's, cycles, and outputs that overwrite inputs."""
    problems = []
    node_ids = registry.Suggester(graph.nodes)  # one index for every dangling reference
    for spec in graph.nodes.values():
        problems += node_problems(spec, graph.nodes, graph.base_dir, node_ids)
    problems += cycle_problems(graph)
    problems += overwrite_problems(graph)
    return problems


def node_problems(spec: NodeSpec, nodes: dict[str, NodeSpec], base_dir: Path,
                  node_ids: registry.Suggester | None = None) -> list[Problem]:
    """Problems of one node: its id, type, parameters and inputs."""
    where = f"nodes.{spec.id}"
    problems = []
    if not ID_PATTERN.match(spec.id):
        problems.append(Problem(where, "node ids use letters, digits, '_' and '-', "
                                       "and start with a letter or '_'"))
    node_type = registry.get(spec.type)
    if node_type is None:
        return problems + [Problem(f"{where}.type", f"unknown node type {spec.type!r}"
                                   + registry.suggest(spec.type, registry.type_ids())
                                   + "; `animsynth nodes` lists them")]
    if spec.cache is not None and spec.cache not in CachePolicy.values():
        problems.append(Problem(f"{where}.cache", f"must be one of {CachePolicy.values()}"))
    return problems + param_problems(spec, base_dir) + input_problems(spec, nodes, node_ids)


def param_problems(spec: NodeSpec, base_dir: Path, only: str | None = None) -> list[Problem]:
    """Unknown, missing, ill-typed or out-of-range parameters, and missing input files."""
    node_type = registry.get(spec.type)
    where = f"nodes.{spec.id}.params"
    problems = []
    for name, value in spec.params.items():
        if only is not None and name != only:
            continue
        param = node_type.params.get(name)
        if param is None:
            problems.append(Problem(f"{where}.{name}", f"unknown parameter of {spec.type}"
                                    + registry.suggest(name, node_type.params)
                                    + f"; it has {sorted(node_type.params) or 'none'}"))
            continue
        message = param.check(value)
        if message is None and param.kind == "path" and value is not None:
            message = missing_path(value, base_dir)
        if message:
            problems.append(Problem(f"{where}.{name}", message))
    if only is None:
        for name, param in node_type.params.items():
            if param.required and name not in spec.params:
                problems.append(Problem(f"{where}.{name}", f"required parameter of {spec.type} "
                                        f"is not set ({param.doc})"))
    if only is None and not problems:
        values = {name: param.default for name, param in node_type.params.items()}
        message = node_type.params_problem({**values, **spec.params})
        if message:
            problems.append(Problem(where, message))
    return problems


def missing_path(value: str, base_dir: Path) -> str | None:
    """Why an input path names nothing usable (with a close match if there is one), or None:
    nothing there, or a FIFO or device, which no reader could finish reading."""
    path = Path(value).expanduser()
    path = path if path.is_absolute() else base_dir / path
    pattern = input_glob(path)
    if glob.has_magic(pattern):
        matches = glob.glob(pattern)
        if not matches:
            return f"no file matches {value!r}"
        return next(filter(None, map(special_file_problem, matches)), None)
    if path.exists():
        return special_file_problem(path)
    siblings = os.listdir(path.parent) if path.parent.is_dir() else []
    close = difflib.get_close_matches(path.name, siblings, n=1)
    hint = f" (did you mean {str(Path(value).parent / close[0])!r}?)" if close else ""
    return f"no such file {value!r}{hint}"


def input_problems(spec: NodeSpec, nodes: dict[str, NodeSpec],
                   node_ids: registry.Suggester | None = None) -> list[Problem]:
    """Unknown ports, missing required inputs, dangling references, type mismatches."""
    node_type = registry.get(spec.type)
    where = f"nodes.{spec.id}.inputs"
    problems = []
    for port, source in spec.inputs.items():
        declared = node_type.inputs.get(port)
        if declared is None:
            problems.append(Problem(f"{where}.{port}", f"{spec.type} has no input {port!r}"
                                    + registry.suggest(port, node_type.inputs)
                                    + f"; its inputs are {sorted(node_type.inputs) or 'none'}"))
            continue
        if isinstance(source, list) != declared.many:
            expected = "a list of references" if declared.many else "one reference 'node.port'"
            problems.append(Problem(f"{where}.{port}", f"expected {expected}"))
            continue
        for text in source if isinstance(source, list) else [source]:
            problems += reference_problems(f"{where}.{port}", text, declared.type, nodes,
                                           node_ids)
    for port, declared in node_type.inputs.items():
        if not declared.optional and port not in spec.inputs:
            problems.append(Problem(f"{where}.{port}", f"required input of {spec.type} is not "
                                    f"connected (it takes a {declared.type})"))
    return problems


def reference_problems(where: str, text: str, expected, nodes: dict[str, NodeSpec],
                       node_ids: registry.Suggester | None = None) -> list[Problem]:
    """Problems of one ``"node.port"`` reference feeding a port of type ``expected``."""
    ref = OutputRef.parse(text)
    upstream = nodes.get(ref.node)
    if upstream is None:
        return [Problem(where, f"refers to {ref.node!r}, which is not a node of this graph"
                        + (node_ids or registry.Suggester(nodes))(ref.node))]
    upstream_type = registry.get(upstream.type)
    if upstream_type is None:
        return []  # reported at the upstream node
    port = ref.port or upstream_type.default_output()
    out = upstream_type.outputs.get(port)
    if out is None:
        return [Problem(where, f"{ref.node} ({upstream.type}) has no output {port!r}"
                        + registry.suggest(port, upstream_type.outputs)
                        + f"; its outputs are {sorted(upstream_type.outputs)}")]
    if not expected.accepts(out.type):
        return [Problem(where, f"type mismatch: {ref.node}.{port} gives a {out.type}, "
                               f"this input takes a {expected}")]
    return []


def cycle_problems(graph: Graph) -> list[Problem]:
    """One problem per cycle of dependencies, naming the nodes around it."""
    problems = []
    dag = graph.dag
    for component in nx.strongly_connected_components(dag):
        if len(component) > 1 or any(dag.has_edge(n, n) for n in component):
            cycle = [u for u, _ in nx.find_cycle(dag.subgraph(component))]
            first = min(range(len(cycle)), key=lambda i: list(graph.nodes).index(cycle[i]))
            cycle = cycle[first:] + cycle[:first]
            problems.append(Problem(f"nodes.{cycle[0]}.inputs", "cycle: "
                                    + " -> ".join(cycle + [cycle[0]])))
    return problems


def overwrite_problems(graph: Graph, extra: dict[str, Written] | None = None) -> list[Problem]:
    """Outputs that would create, replace or delete a file the same graph reads, and
    outputs that write the same file.

    Parameters
    ----------
    graph : the graph
    extra : files written besides the nodes' outputs, by the name that sets them
        (``{"--report": Written(...)}``)
    """
    reads: list[tuple[str, Reads]] = []
    writes: list[tuple[str, Written]] = []
    for spec in graph.nodes.values():
        node_type = registry.get(spec.type)
        if node_type is None:
            continue
        for name, value in spec.params.items():
            param = node_type.params.get(name)
            if param is None or not isinstance(value, str) or param.check(value):
                continue  # an unusable path is reported by param_problems
            where = f"nodes.{spec.id}.params.{name}"
            path = str(graph.resolve_path(value))
            try:
                if param.kind == "path":
                    reads.append((where, reads_of(path)))
                elif param.kind == "output_path":
                    writes.append((where, node_type.written(name, path)))
            except (OSError, RuntimeError, ValueError):
                continue  # an unreadable or looping path is reported as missing elsewhere
    writes += list((extra or {}).items())
    problems = []
    for where, written in writes:
        for read_where, read in reads:
            clash = clashes(written, read)
            if clash is not None:
                problems.append(Problem(where, f"would overwrite {_shown(clash, graph)!r}, which "
                                f"{read_where} reads; write somewhere else"))
                break
    for i, (where, written) in enumerate(writes):
        for other_where, other in writes[:i]:
            both = overlapping(written, other)
            if both is not None:
                problems.append(Problem(where, f"writes {_shown(both, graph)!r}, which {other_where} "
                                        "writes too; give each output its own file"))
                break
    return problems


def _shown(path: Path, graph: Graph) -> str:
    """A path as a user would write it: relative to the graph's folder when inside it."""
    folder = resolved(graph.base_dir)
    return str(path.relative_to(folder)) if path.is_relative_to(folder) else str(path)
