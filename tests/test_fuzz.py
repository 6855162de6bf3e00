"""Property-based fuzzing: no graph file crashes the CLI, no mesh file crashes a reader.

Cases per run: 300 random JSON documents, 300 mutated valid graphs, 400
corrupted mesh, point-cache and marker files (the ``max_examples`` below).
"""

from __future__ import annotations

import json

import numpy as np
import pytest
import toynodes  # noqa: F401  (node types the graphs use)
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from animsynth.nodes.formats import (
    read_animation,
    read_markers,
    read_mesh,
    write_animation,
    write_mesh,
)
from animsynth.nodes.kernels.errors import InvalidInput
from animsynth.nodes.kernels.mesh import Animation, Mesh
from animsynth.runtime.cli import main

VALID = {"animsynth": 1, "nodes": {
    "a": {"type": "toy_const", "params": {"value": [1, 2]}},
    "b": {"type": "toy_const", "params": {"value": [3, 4]}},
    "s": {"type": "toy_add", "inputs": {"a": "a", "b": "b"}},
    "y": {"type": "toy_scale", "inputs": {"x": "s"}, "params": {"factor": 2, "round": True}},
    "t": {"type": "toy_total", "inputs": {"xs": ["a", "y"]}},
}}

json_values = st.recursive(
    st.none() | st.booleans() | st.integers(-10**12, 10**12) | st.floats(allow_nan=False)
    | st.text(max_size=12),
    lambda children: st.lists(children, max_size=4) | st.dictionaries(st.text(max_size=8),
                                                                       children, max_size=4),
    max_leaves=20)
names = st.sampled_from(["a", "b", "s", "y", "t", "zz", "a.value", "s.sum", "", "y.y", "t.nope"])
types_ = st.sampled_from(["toy_const", "toy_add", "toy_scale", "toy_total", "toy_split",
                          "toy_cnst", "", "load_mesh"])


@st.composite
def mutated_graphs(draw):
    graph = json.loads(json.dumps(VALID))
    for _ in range(draw(st.integers(1, 4))):
        if not isinstance(graph.get("nodes"), dict):
            break  # the mutations so far broke the structure; that is one case
        node = draw(st.sampled_from(sorted(graph["nodes"]) or ["a"]))
        spec = graph["nodes"].setdefault(node, {"type": "toy_const"})
        if not isinstance(spec, dict):
            continue
        action = draw(st.integers(0, 7))
        if action == 0:
            spec["type"] = draw(types_)
        elif action == 1 and isinstance(spec.get("params", {}), dict):
            spec.setdefault("params", {})[draw(st.sampled_from(["value", "factor", "round", "x"]))] \
                = draw(json_values)
        elif action == 2 and isinstance(spec.get("inputs", {}), dict):
            spec.setdefault("inputs", {})[draw(st.sampled_from(["a", "b", "x", "xs"]))] = draw(
                names | st.lists(names, max_size=3))
        elif action == 3:
            graph["nodes"].pop(node)
        elif action == 4:
            graph["nodes"][draw(st.text(max_size=6))] = draw(json_values)
        elif action == 5:
            spec[draw(st.sampled_from(["cache", "type", "params", "extra"]))] = draw(json_values)
        elif action == 6:
            graph[draw(st.sampled_from(["animsynth", "nodes", "other"]))] = draw(json_values)
        elif action == 7:
            spec["inputs"] = {"x": node}  # a cycle onto itself
    return graph


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(document=json_values)
def test_random_json_is_rejected_cleanly(tmp_path, document, capsys):
    path = tmp_path / "g.json"
    path.write_text(json.dumps(document))
    assert main(["validate", str(path)]) == 2
    assert "Traceback" not in capsys.readouterr().err


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(graph=mutated_graphs())
def test_mutated_graphs_run_or_are_rejected_cleanly(tmp_path, graph, capsys):
    path = tmp_path / "g.json"
    path.write_text(json.dumps(graph))
    assert main(["run", str(path), "--no-cache", "-q"]) in (0, 2)
    assert "Traceback" not in capsys.readouterr().err


TETRA = Mesh(np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1.0]]),
             np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]]))


@pytest.fixture(scope="module")
def samples(tmp_path_factory) -> dict[str, bytes]:
    folder = tmp_path_factory.mktemp("samples")
    files = {}
    for ext in ("obj", "ply", "npz"):
        write_mesh(folder / f"m.{ext}", TETRA)
        files[ext] = (folder / f"m.{ext}").read_bytes()
    (folder / "m.off").write_text("OFF\n4 4 0\n0 0 0\n1 0 0\n0 1 0\n0 0 1\n"
                                  "3 0 2 1\n3 0 1 3\n3 0 3 2\n3 1 2 3\n")
    files["off"] = (folder / "m.off").read_bytes()
    write_animation(folder / "a.pc2", Animation(TETRA, np.stack([TETRA.vertices] * 3)))
    files["pc2"] = (folder / "a.pc2").read_bytes()
    files["txt"] = b"0 1\n2 3 # pair\n"
    return files


def read_any(path, ext: str):
    if ext == "pc2":
        return read_animation(path, reference=TETRA)
    if ext == "txt":
        return read_markers(path, 4, 4)
    return read_mesh(path)


@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(ext=st.sampled_from(["obj", "ply", "npz", "off", "pc2", "txt"]), data=st.data())
def test_corrupted_files_give_a_clear_error_quickly(tmp_path, samples, ext, data):
    original = samples[ext]
    how = data.draw(st.integers(0, 3))
    if how == 0:  # truncated
        blob = original[:data.draw(st.integers(0, len(original)))]
    elif how == 1:  # bytes overwritten
        blob = bytearray(original)
        for _ in range(data.draw(st.integers(1, 8))):
            blob[data.draw(st.integers(0, len(blob) - 1))] = data.draw(st.integers(0, 255))
        blob = bytes(blob)
    elif how == 2:  # garbage
        blob = data.draw(st.binary(max_size=512))
    else:  # a header claiming a huge count
        blob = original.replace(b"4", b"999999999999", 1)
    path = tmp_path / f"f.{ext}"
    path.write_bytes(blob)
    try:
        read_any(path, ext)
    except InvalidInput as error:
        assert "f." + ext in str(error)
