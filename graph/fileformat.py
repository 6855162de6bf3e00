"""Graph files: JSON in, JSON out, every problem reported with its line.

The format is versioned by its top-level ``"animsynth": 1`` key. Loading
checks the structure (:data:`~animsynth.graph.validate.SCHEMA`), then every
node, and raises one :class:`~animsynth.graph.errors.GraphError` listing all
problems, each located as ``file:line: nodes.id.params.name: message``.
Saving writes the specs as they are (defaults are not added), so a file
that loads saves back to the same JSON.
"""

from __future__ import annotations

import bisect
import json
import re
from pathlib import Path
from typing import Any

from animsynth.graph.errors import GraphError, Problem
from animsynth.graph.footprint import special_file_problem
from animsynth.graph.model import Graph, NodeSpec
from animsynth.graph.registry import suggest
from animsynth.graph.scratch import atomic_write
from animsynth.graph.validate import graph_problems, schema_problems


def load_graph(path: str | Path, overrides: list[tuple[str, str, Any]] = ()) -> Graph:
    """Read and validate a graph file, after setting ``(node, param, value)`` overrides.

    Raises
    ------
    GraphError
        the file cannot be read or parsed, or any problem in it; all problems at once.
    """
    path = Path(path)
    try:
        problem = special_file_problem(path)
        if problem:
            raise GraphError([Problem("(file)", f"cannot read: {problem}")], str(path))
        with open(path, "rb") as handle:
            data = handle.read(MAX_GRAPH_BYTES + 1)
        if len(data) > MAX_GRAPH_BYTES:
            raise GraphError([Problem("(file)", f"larger than {MAX_GRAPH_BYTES >> 20} MB; "
                                      "a graph file names its data, it does not hold it")],
                             str(path))
        text = data.decode("utf-8")
    except (OSError, UnicodeDecodeError) as error:
        raise GraphError([Problem("(file)", f"cannot read: {error}")], str(path)) from None
    return graph_from_text(text, path, overrides)


MAX_GRAPH_BYTES = 64 << 20


def graph_from_text(text: str, path: Path,
                    overrides: list[tuple[str, str, Any]] = ()) -> Graph:
    """A validated graph from a graph file's text; ``path`` locates messages and paths."""
    try:
        data = json.loads(text)
    except json.JSONDecodeError as error:
        raise GraphError([Problem(f"line {error.lineno} column {error.colno}",
                                  f"not valid JSON: {error.msg}")], str(path)) from None
    except RecursionError:
        raise GraphError([Problem("(file)", "not a graph: JSON nested too deeply")],
                         str(path)) from None
    problems = schema_problems(data)
    if not problems or _nodes_usable(data):
        graph = graph_from_json(data, path.parent)
        for node_id, param, value in overrides:
            if node_id in graph.nodes:
                graph.nodes[node_id].params[param] = value
            else:
                problems.append(Problem(f"--set {node_id}.{param}", f"no node {node_id!r}"
                                        + suggest(node_id, graph.nodes)))
        problems += [_at_override(p, overrides) for p in graph_problems(graph)]
    if problems:
        locator = _Locator(text)
        raise GraphError([p if p.location.startswith("--set") else _with_line(p, locator)
                          for p in problems], str(path))
    return graph


def _at_override(problem: Problem, overrides: list[tuple[str, str, Any]]) -> Problem:
    """A problem of a parameter set on the command line, located there, not in the file."""
    for node_id, param, _ in overrides:
        if problem.location == f"nodes.{node_id}.params.{param}":
            return Problem(f"--set {node_id}.{param}", problem.message)
    return problem


def graph_from_json(data: dict[str, Any], base_dir: str | Path) -> Graph:
    """A graph from parsed JSON, without validation (see ``graph_problems``)."""
    graph = Graph(base_dir)
    for node_id, node in data["nodes"].items():
        graph.nodes[node_id] = NodeSpec(node_id, node["type"], dict(node.get("params", {})),
                                        dict(node.get("inputs", {})), node.get("cache"))
    return graph


def save_graph(graph: Graph, path: str | Path) -> None:
    """Write a graph file atomically (a temp file renamed over the target)."""
    with atomic_write(path) as file:
        file.write((json.dumps(graph.to_json(), indent=2) + "\n").encode("utf-8"))


def _nodes_usable(data: Any) -> bool:
    """Whether the node entries are well-formed enough to check one by one."""
    if not isinstance(data, dict) or not isinstance(data.get("nodes"), dict):
        return False
    def reference_list(value: Any) -> bool:
        return isinstance(value, str) or (isinstance(value, list)
                                          and all(isinstance(v, str) for v in value))

    return all(isinstance(n, dict) and isinstance(n.get("type"), str)
               and isinstance(n.get("params", {}), dict) and isinstance(n.get("inputs", {}), dict)
               and all(reference_list(v) for v in n.get("inputs", {}).values())
               and isinstance(n.get("cache", ""), str)
               for n in data["nodes"].values())


def _with_line(problem: Problem, locator: _Locator) -> Problem:
    """The problem with the line of the JSON key its location ends at, where findable."""
    line = locator.line_of(problem.location)
    return problem if line is None else Problem(f"line {line}: {problem.location}", problem.message)


class _Locator:
    """Finds the line of a dotted location (``nodes.warp.params.weight``) in a JSON text.

    The text is scanned once: every ``"key":`` and where each bracket closes. A
    location is then found key by key inside the previous key's value with binary
    searches, so locating every problem of a graph with thousands of them costs
    little more than one scan.
    """

    _KEY = re.compile(r'"((?:[^"\\\n]|\\.)*)"\s*:')

    def __init__(self, text: str) -> None:
        self.text = text
        self.keys: dict[str, list[tuple[int, int]]] = {}  # key -> [(key start, value start)]
        for match in self._KEY.finditer(text):
            self.keys.setdefault(match.group(1), []).append((match.start(), match.end()))
        self.closing = _closing_brackets(text)
        self.newlines = [i for i, char in enumerate(text) if char == "\n"]

    def line_of(self, location: str) -> int | None:
        start, end, found = 0, len(self.text), None
        for key in location.split("."):
            positions = self.keys.get(key, [])
            index = bisect.bisect_left(positions, (start, -1))
            if index == len(positions) or positions[index][0] >= end:
                break
            found, value = positions[index]
            start, end = value, self._value_end(value)
        return None if found is None else bisect.bisect_left(self.newlines, found) + 1

    def _value_end(self, start: int) -> int:
        while start < len(self.text) and self.text[start] in " \t\r\n":
            start += 1
        return self.closing.get(start, start)


def _closing_brackets(text: str) -> dict[int, int]:
    """Offset of every ``{`` or ``[`` outside strings -> the offset just past its match."""
    closing, stack, in_string, escaped = {}, [], False, False
    for index, char in enumerate(text):
        if in_string:
            if escaped:
                escaped = False
            elif char == "\\":
                escaped = True
            elif char == '"':
                in_string = False
        elif char == '"':
            in_string = True
        elif char in "{[":
            stack.append(index)
        elif char in "}]" and stack:
            closing[stack.pop()] = index + 1
    return closing
