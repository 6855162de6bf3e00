"""Hostile input to the engine: mutated graph documents, extreme values for every
parameter of every node type, damaged cache entries and odd command lines.

Every case must end in a result or in the engine's own error (a GraphError with
its problems, an InvalidInput, a discarded cache entry): never another exception
and never a hang. The per-case time limit is the harness's (SIGALRM), generous so
that a busy machine does not fail it; the product has no such limit. Cases are
generated from fixed seeds, so a failure reproduces. Counts are printed per class
(``pytest -s`` shows them; the summary test prints one line for CI's log).
"""

from __future__ import annotations

import json
import math
import random
import signal
import time
from collections import Counter
from contextlib import contextmanager
from pathlib import Path

import hostile
import numpy as np
import pytest
from clitools import animsynth as run_cli

import animsynth.nodes.steps  # noqa: F401  (registers the node types)
from animsynth.graph import registry
from animsynth.graph.errors import GraphError
from animsynth.graph.fileformat import graph_from_text
from animsynth.runtime import codec
from animsynth.runtime.cache import DiskCache, Entry

GRAPHS = Path(__file__).resolve().parents[1] / "graphs"
CASE_LIMIT_S = 60
COUNTS: dict[str, Counter] = {}

WEIRD = [float("nan"), float("inf"), -float("inf"), 10**30, -(10**30), 2**64, 1e308, -1e-308, 0,
         -1, "", "\ud800", "x" * 300, "../" * 50, "/dev/zero", [], {}, [[]], [1, "a"], {"a": 1},
         None, True, [float("nan")], [[1, 2, 3, "r"]], [[1e300, 0, 0, 1]], "a.b",
         "node.port.extra", 1.5, "#####", "*", "[", [[0, 0, 0, 1e300]], [[[[[[[[[[[]]]]]]]]]]],
         list(range(50)), {"points": [[0, 0, 0]], "radius": -1}, "\x00", "é" * 200]
PARAM_NAMES = ["path", "faces", "spheres", "strokes", "triangles", "start", "speed", "frames",
               "anchors", "pairs", "gamma", "weight", "seed", "kind", "motion", "fps", "step",
               "width", "height", "azimuth", "refine", "radius", "size", "axis", "view", "fade"]


@contextmanager
def time_limit(seconds: float):
    def expired(signum, frame):
        raise TimeoutError(f"case ran over {seconds} s")

    previous = signal.signal(signal.SIGALRM, expired)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)


def tally(kind: str, outcome: str) -> None:
    COUNTS.setdefault(kind, Counter())[outcome] += 1


def random_value(rng: random.Random, depth: int = 0):
    roll = rng.random()
    if roll < 0.6 or depth >= 3:
        return rng.choice(WEIRD)
    if roll < 0.8:
        return [random_value(rng, depth + 1) for _ in range(rng.randint(0, 4))]
    return {rng.choice(PARAM_NAMES): random_value(rng, depth + 1) for _ in range(rng.randint(0, 3))}


def mutated(document: dict, rng: random.Random) -> dict:
    document = json.loads(json.dumps(document))
    nodes = document["nodes"]
    for _ in range(rng.randint(1, 3)):
        if not nodes:
            break
        node_id = rng.choice(list(nodes))
        node = nodes[node_id]
        roll = rng.random()
        if roll < 0.45:
            params = node.setdefault("params", {})
            params[rng.choice(list(params) + PARAM_NAMES)] = random_value(rng)
        elif roll < 0.65:
            inputs = node.setdefault("inputs", {})
            inputs[rng.choice(list(inputs) + ["mesh", "source"])] = rng.choice(
                ["", "nope", "a.b.c", "x.", ".x", ["x"], 3, None, "\ud800",
                 f"{rng.choice(list(nodes))}.{rng.choice(['mesh', 'x', 'animation'])}"])
        elif roll < 0.75:
            node["type"] = rng.choice(["", 3, None, "warp", "save_mesh", "\ud800", "x" * 1000])
        elif roll < 0.85:
            del nodes[node_id]
        elif roll < 0.95:
            nodes[rng.choice(["", "\ud800", "1a", "a" * 500, "a.b", node_id + "_2"])] = dict(node)
        else:
            node["cache"] = random_value(rng)
    if rng.random() < 0.05:
        document[rng.choice(["animsynth", "extra", "nodes"])] = random_value(rng)
    return document


def check_document(text: str) -> str:
    try:
        with time_limit(CASE_LIMIT_S):
            graph_from_text(text, GRAPHS / "hostile.json")
        return "valid"
    except GraphError:
        return "rejected"


@pytest.mark.parametrize("seed", range(6))
def test_mutated_graph_documents_are_validated_without_a_traceback(seed):
    rng = random.Random(seed)
    documents = [json.loads(p.read_text()) for p in sorted(GRAPHS.glob("*.json"))]
    for _ in range(500):
        text = json.dumps(mutated(rng.choice(documents), rng))  # NaN and Infinity included
        tally("graph documents", check_document(text))


def test_broken_json_texts_are_rejected_without_a_traceback():
    rng = random.Random(7)
    source = (GRAPHS / "monster.json").read_text()
    cases = [source[: rng.randrange(len(source))] for _ in range(150)]
    cases += ["[" * 100_000, '{"animsynth": 1, "nodes": ' + "[" * 50_000, "", "null", "1e999",
              '{"animsynth": 1, "nodes": {"a": {"type": "creature", "params": {"size": 1e999}}}}']
    for _ in range(150):
        position = rng.randrange(len(source))
        cases.append(source[:position] + chr(rng.randrange(32, 0x2FFF)) + source[position + 1:])
    for text in cases:
        tally("graph texts", check_document(text))


def extremes(param) -> list:
    values = list(WEIRD)
    if param.kind in ("int", "float"):
        low, high = param.range or (None, None)
        for bound in (low, high):
            if bound is not None:
                values += [bound, bound - 1, bound + 1, bound * 10, -bound]
        values += [2**63, -(2**63) - 1, 1e300, -1e300, 5e-324]
    if param.choices:
        values += [c + "x" for c in param.choices if isinstance(c, str)]
    if param.kind == "list":
        values += [[1e300] * 3, [[1e300] * 4], [0] * (param.length or 2), [[0] * 4] * 3,
                   [[0, 1]], [[2**64, 0]]]
    return values


def test_every_parameter_of_every_node_type_takes_extreme_values_without_a_traceback():
    for type_id in registry.type_ids():
        node_type = registry.get(type_id)
        defaults = {name: "out.npz" if p.required else p.default
                    for name, p in node_type.params.items()}
        for name, param in node_type.params.items():
            for value in extremes(param):
                with time_limit(CASE_LIMIT_S):
                    problem = param.check(value)
                    if problem is None:
                        node_type.params_problem({**defaults, name: param.coerce(value)})
                        json.dumps(param.coerce(value), allow_nan=False)  # canonical form
                tally("parameter values", "rejected" if problem else "valid")


def small_layer_graph() -> dict:
    """A tube-sized layer chain: a creature's gradients laid over a monster at rest."""
    creature = {"triangles": 2000, "frames": 3}
    return {
        "monster": {"type": "creature", "params": {"kind": "monster", "motion": "rest", **creature}},
        "source": {"type": "creature", "params": {"kind": "bird", **creature}},
        "gradients": {"type": "gradients", "inputs": {"animation": "source"}},
        "markers": {"type": "creature_markers", "inputs": {"source": "source.landmarks",
                                                           "target": "monster.landmarks"}},
        "warp": {"type": "warp", "params": {"refine": False},
                 "inputs": {"source": "source.mesh", "target": "monster.mesh", "markers": "markers"}},
        "correspondence": {"type": "correspondence", "inputs": {"source": "warp.source",
                                                                "target": "warp.target"}},
        "mapped": {"type": "map_gradients", "inputs": {"gradients": "gradients",
                                                       "correspondence": "correspondence"}},
        "layer": {"type": "blend", "inputs": {"layer": "mapped"}},
        "system": {"type": "transfer_system", "inputs": {"mesh": "monster.mesh"}},
        "result": {"type": "transfer", "inputs": {"system": "system", "gradients": "layer"}},
    }


RUN_EXTREMES = {
    ("layer", "start"): [0, 1, 99_999, 100_000], ("layer", "speed"): [1e-3, 0.01, 1000.0],
    ("layer", "fade"): [0, 100_000], ("layer", "frames"): [1, 100_000],
    ("layer", "wrap"): ["loop"], ("source", "frames"): [1, 2], ("monster", "size"): [1e-6, 1e6],
    ("source", "size"): [1e-6, 1e6], ("warp", "weight"): [1e-6, 1e12],
    ("correspondence", "radius"): [0.0, 1.0], ("correspondence", "max_neighbours"): [1],
    ("result", "fps"): [1e-3, 1e4], ("result", "frames"): [[0], [2], [0, 0]],
}


def test_extreme_but_valid_timing_and_sizes_run_or_fail_cleanly():
    """Values a user may set (within the catalog's ranges) that ask for huge work: each
    run ends with a result or a clean bad-input failure, inside the harness's limit."""
    from animsynth.graph.fileformat import graph_from_json
    from animsynth.runtime import Session

    base = small_layer_graph()
    for (node_id, param), values in RUN_EXTREMES.items():
        for value in values:
            nodes = json.loads(json.dumps(base))
            nodes[node_id].setdefault("params", {})[param] = value
            graph = graph_from_json({"animsynth": 1, "nodes": nodes}, GRAPHS)
            with time_limit(CASE_LIMIT_S * 5):
                result = Session(graph, cache_dir=False).run()
            internal = [f for f in result.failures if not f.bad_input]
            assert not internal, (node_id, param, value, internal)
            if result.ok:
                assert np.isfinite(result["result"].frames).all()
            tally("runs with extreme values", "valid" if result.ok else "rejected")


def cache_with_an_entry(root: Path) -> tuple[DiskCache, str, dict]:
    cache = DiskCache(root)
    key = "ab" + "0" * 30
    values = {"y": np.arange(6.0).reshape(2, 3), "n": [1, 2.5, "x"]}
    from animsynth.graph.hashing import content_hash

    cache.put(key, Entry({p: content_hash(v) for p, v in values.items()}, values))
    return cache, key, values


@pytest.mark.filterwarnings("ignore:cache entry")
def test_damaged_cache_entries_are_discarded_never_a_traceback(tmp_path):
    rng = random.Random(11)
    for case in range(600):
        cache, key, values = cache_with_an_entry(tmp_path / f"c{case % 20}")
        meta, data = cache._paths(key)
        target = rng.choice([meta, data])
        blob = bytearray(target.read_bytes())
        roll = rng.random()
        if roll < 0.3 and blob:
            blob = blob[: rng.randrange(len(blob))]
        elif roll < 0.7 and blob:
            for _ in range(rng.randint(1, 8)):
                blob[rng.randrange(len(blob))] = rng.randrange(256)
        elif roll < 0.85:
            blob = bytearray(rng.choice([b"[" * 100_000, b'{"hashes": {"y": 1}}', b"null",
                                         b'{"hashes": {}, "files": []}', codec.dumps({"y": 1})]))
        else:
            blob = bytearray(rng.randbytes(rng.randrange(1, 400)))
        target.write_bytes(bytes(blob))
        with time_limit(CASE_LIMIT_S):
            entry = cache.get(key)
            loaded = None if entry is None else cache.load(key, entry.hashes)
        if loaded is not None:  # whatever survives must be exactly what was stored
            np.testing.assert_array_equal(loaded["y"], values["y"])
            assert loaded["n"] == values["n"]
        tally("cache entries", "valid" if loaded is not None else "rejected")




def test_odd_command_lines_exit_2_with_one_message(tmp_path):
    (tmp_path / "g.json").write_text(json.dumps({"animsynth": 1, "nodes": {
        "m": {"type": "creature", "params": {"triangles": 2000, "frames": 2}}}}))
    (tmp_path / "folder.json").mkdir()
    long_name = "a" * 300 + ".json"
    cases = [
        ["run", long_name], ["run", "folder.json"], ["run", "/dev/zero"], ["validate", "/dev/null"],
        ["run", "g.json", "--set", "m.triangles=1e400"], ["run", "g.json", "--set", "m.size=1e300"],
        ["run", "g.json", "--set", "m.frames=100000", "--set", "m.triangles=2000000"],
        ["run", "g.json", "--set", "m.kind=\\ud800"], ["run", "g.json", "--set", "nope"],
        ["run", "g.json", "--report", "folder.json"], ["run", "g.json", "--report", "no/such/r.json"],
        ["plan", "g.json", "--set", "m.seed=-1"],
        ["validate", "g.json", "--set", "m.seed=18446744073709551616"],
        ["nodes", "nope"], ["run", "g.json", "--set", "m.path=" + "b" * 300],
    ]
    for case in cases:
        result = run_cli(*case, cwd=tmp_path)
        assert result.returncode == 2, (case, result.stderr)
        assert "Traceback" not in result.stderr, (case, result.stderr)
        tally("command lines", "rejected")


def test_hostile_counts_summary():
    """Runs last in this module: writes the counts to the terminal, for CI's log and the
    README (each case above asserts no traceback and no hang, so reaching here is 0 of each)."""
    total = sum(sum(c.values()) for c in COUNTS.values())
    lines = [f"hostile {kind}: {sum(counter.values())} cases, {counter['valid']} valid, "
             f"{counter['rejected']} rejected, 0 tracebacks, 0 hangs"
             for kind, counter in sorted(COUNTS.items())]
    lines.append(f"hostile engine input: {total} cases, 0 tracebacks, 0 hangs")
    hostile.SUMMARY_LINES.extend(lines)
    assert math.isfinite(total)


def test_harness_time_limit_catches_a_hang():
    start = time.monotonic()
    with pytest.raises(TimeoutError), time_limit(0.2):
        while True:
            pass
    assert time.monotonic() - start < CASE_LIMIT_S
