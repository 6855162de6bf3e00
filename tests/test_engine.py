"""The engine, proven on toy arithmetic nodes: keys, caches, early cutoff, failures, plans."""

from __future__ import annotations

import json

import numpy as np
import pytest
import toynodes

from animsynth.graph import Graph, GraphError, load_graph, save_graph
from animsynth.graph.errors import UnhashableValueError
from animsynth.graph.hashing import content_hash
from animsynth.runtime import Session
from animsynth.runtime.events import NodeFinished, NodeProgress, NodeStarted


def chain(base_dir=None) -> Graph:
    """a, b constants; s = a + b; y = 2 s; z = y / 2 (rounded); c independent of all."""
    g = Graph(base_dir)
    a = g.add("a", "toy_const", value=[1.0, 2.0])
    b = g.add("b", "toy_const", value=[3.0, 4.0])
    s = g.add("s", "toy_add", a=a, b=b)
    y = g.add("y", "toy_scale", x=s, factor=2.0)
    g.add("z", "toy_scale", x=y, factor=0.5, round=True)
    g.add("c", "toy_const", value=[9.0])
    return g


@pytest.fixture
def session(tmp_path):
    toynodes.CALLS.clear()
    return Session(chain(tmp_path), cache_dir=tmp_path / "cache")


def computed(result) -> set[str]:
    return {n for n, s in result.statuses.items() if s == "computed"}


def test_first_run_computes_everything_and_values_are_right(session):
    result = session.run()
    assert computed(result) == {"a", "b", "s", "y", "z", "c"}
    np.testing.assert_array_equal(result["y"], [8.0, 12.0])
    np.testing.assert_array_equal(result["z.y"], [4.0, 6.0])


def test_second_run_computes_nothing(session):
    session.run()
    toynodes.CALLS.clear()
    result = session.run()
    assert set(result.statuses.values()) == {"cached"}
    assert sum(toynodes.CALLS.values()) == 0


def test_param_change_recomputes_exactly_the_node_and_its_descendants(session):
    session.run()
    session.set("y", "factor", 3.0)
    result = session.run()
    assert computed(result) == {"y", "z"}
    assert {n for n, s in result.statuses.items() if s == "cached"} == {"a", "b", "s", "c"}
    np.testing.assert_array_equal(result["z"], [6.0, 9.0])


def test_early_cutoff_keeps_descendants_cached(session):
    session.run()
    toynodes.CALLS.clear()
    # z = round(0.5 * y): a tiny change of y's factor leaves z's input... no, z's *output* equal.
    session.set("z", "factor", 0.501)
    result = session.run()
    assert computed(result) == {"z"}
    # Now make a node recompute to an identical output, and check its child stays cached.
    g = session.graph
    g.add("w", "toy_scale", x="z", factor=1.0)
    session.run()
    session.set("z", "factor", 0.502)  # round(0.502 * y) == round(0.5 * y)
    result = session.run()
    assert result.statuses["z"] == "computed"
    assert result.statuses["w"] == "cached"
    assert toynodes.CALLS["w"] == 1  # computed once, when it was added


def test_memory_cache_alone_serves_a_long_lived_session(tmp_path):
    toynodes.CALLS.clear()
    session = Session(chain(tmp_path), cache_dir=False)
    session.run()
    session.set("a", "value", [5.0, 5.0])
    result = session.run()
    assert computed(result) == {"a", "s", "y", "z"}


def test_disk_cache_is_shared_between_sessions(tmp_path):
    Session(chain(tmp_path), cache_dir=tmp_path / "cache").run()
    toynodes.CALLS.clear()
    other = Session(chain(tmp_path), cache_dir=tmp_path / "cache")
    other.set("y", "factor", 3.0)
    result = other.run()
    assert computed(result) == {"y", "z"}
    # y recomputed from s, whose value came from disk, not from a compute.
    assert toynodes.CALLS["s"] == 0


def test_arrays_differing_in_dtype_or_shape_hash_differently():
    base = np.zeros(6, dtype=np.float64)
    assert content_hash(base) != content_hash(base.astype(np.float32))
    assert content_hash(base) != content_hash(base.reshape(2, 3))
    assert content_hash(base.reshape(2, 3)) != content_hash(base.reshape(3, 2))
    assert content_hash(base) == content_hash(np.zeros(6))
    assert content_hash(np.arange(6).reshape(2, 3).T) == content_hash(
        np.ascontiguousarray(np.arange(6).reshape(2, 3).T))


def test_hashing_an_unhashable_value_is_a_clear_error(tmp_path):
    with pytest.raises(UnhashableValueError, match="memory_only"):
        content_hash(toynodes.Opaque(1))
    g = Graph(tmp_path)
    g.add("u", "toy_unhashable")
    result = Session(g, cache_dir=False).run()
    assert result.statuses == {"u": "failed"}
    failure = result.failures[0]
    assert failure.node_id == "u" and not failure.bad_input
    assert "cannot fingerprint" in str(failure)


def test_memory_only_outputs_are_recomputed_in_a_new_process(tmp_path):
    def graph():
        g = Graph(tmp_path)
        x = g.add("x", "toy_const", value=[1.0])
        f = g.add("f", "toy_factor", x=x)
        g.add("apply", "toy_apply", solver=f, x=x)
        return g

    Session(graph(), cache_dir=tmp_path / "cache").run()
    toynodes.CALLS.clear()
    second = Session(graph(), cache_dir=tmp_path / "cache")
    second.run()
    assert sum(toynodes.CALLS.values()) == 0  # nothing needed the factorization's value
    other = second.graph.add("other", "toy_const", value=[2.0])
    second.graph.add("again", "toy_apply", solver="f", x=other)
    # The plan says so before the run: the factorization must be made again here.
    planned = {item.node_id: item for item in second.plan()}
    assert planned["f"].status == "recompute" and "memory only" in planned["f"].reason
    assert planned["x"].status == "cached" and planned["apply"].status == "cached"
    result = second.run()
    assert result.statuses["again"] == "computed"
    assert result.statuses["f"] == "computed"  # its value lived only in the first process
    assert "not kept" in result.states["f"].reason
    np.testing.assert_array_equal(result["again"], [4.0])


def test_failing_node_is_named_its_descendants_blocked_and_other_branches_finish(tmp_path):
    g = Graph(tmp_path)
    a = g.add("a", "toy_const", value=[1.0, 2.0])
    bad = g.add("bad", "toy_fail", x=a)
    after = g.add("after", "toy_scale", x=bad)
    g.add("save_after", "toy_save", x=after, path="after.txt")
    ok = g.add("ok", "toy_scale", x=a, factor=3.0)
    g.add("save_ok", "toy_save", x=ok, path="ok.txt")
    result = Session(g, cache_dir=False).run()
    assert result.statuses == {"a": "computed", "bad": "failed", "after": "blocked",
                               "save_after": "blocked", "ok": "computed", "save_ok": "computed"}
    failure = result.failures[0]
    assert failure.node_id == "bad" and failure.type_id == "toy_fail" and failure.bad_input
    assert "node 'bad' (toy_fail)" in str(failure)
    assert not (tmp_path / "after.txt").exists()
    assert (tmp_path / "ok.txt").read_text() == "3.0 6.0"


def test_a_node_failing_midway_leaves_no_partial_output_file(tmp_path):
    g = Graph(tmp_path)
    a = g.add("a", "toy_const", value=[1.0, 2.0, 3.0, 4.0])
    g.add("save", "toy_save", x=a, path="out.txt", fail_midway=True)
    result = Session(g, cache_dir=False).run()
    assert result.statuses["save"] == "failed"
    assert sorted(p.name for p in tmp_path.iterdir()) == []


def test_deleted_output_file_is_written_again(tmp_path):
    g = Graph(tmp_path)
    a = g.add("a", "toy_const", value=[1.0])
    g.add("save", "toy_save", x=a, path="out.txt")
    session = Session(g, cache_dir=tmp_path / "cache")
    session.run()
    assert session.run().statuses["save"] == "cached"
    (tmp_path / "out.txt").unlink()
    assert session.plan()[-1].reason == "a file it wrote is missing or was changed"
    assert session.run().statuses["save"] == "computed"
    assert (tmp_path / "out.txt").exists()


def test_edited_input_file_invalidates_what_depends_on_it(tmp_path):
    (tmp_path / "numbers.txt").write_text("1 2 3")
    g = Graph(tmp_path)
    x = g.add("x", "toy_load", path="numbers.txt")
    g.add("y", "toy_scale", x=x, factor=2.0)
    g.add("c", "toy_const", value=[1.0])
    session = Session(g, cache_dir=tmp_path / "cache")
    session.run()
    (tmp_path / "numbers.txt").write_text("1 2 4")
    plan = {item.node_id: item for item in session.plan()}
    assert plan["x"].status == "recompute" and "the file of path changed" in plan["x"].reason
    result = session.run()
    assert computed(result) == {"x", "y"}
    np.testing.assert_array_equal(result["y"], [2.0, 4.0, 8.0])


def test_cache_policy_always_and_never_store(tmp_path):
    g = Graph(tmp_path)
    a = g.add("a", "toy_const", value=[1.0], cache="always")
    g.add("b", "toy_scale", x=a, cache="never_store")
    Session(g, cache_dir=tmp_path / "cache").run()
    result = Session(g.copy(), cache_dir=tmp_path / "cache").run()
    assert result.statuses == {"a": "computed", "b": "computed"}  # b was never on disk
    session = Session(g.copy(), cache_dir=tmp_path / "cache")
    session.run()
    assert session.run().statuses == {"a": "computed", "b": "cached"}  # early cutoff, memory


def test_statuses_and_policies_are_enum_members_that_are_their_strings(tmp_path):
    from animsynth.graph.node import CachePolicy
    from animsynth.runtime import Decision, Status

    g = Graph(tmp_path)
    g.add("a", "toy_const", value=[1.0], cache=CachePolicy.NEVER_STORE)
    session = Session(g, cache_dir=tmp_path / "cache")
    (status,) = session.run().statuses.values()
    assert status is Status.COMPUTED and status == "computed" and f"{status:<9}|" == "computed |"
    assert session.plan()[0].status is Decision.CACHED
    assert json.dumps([Status.BLOCKED, Decision.DEPENDS, CachePolicy.ALWAYS]) == (
        '["blocked", "depends", "always"]')
    assert g.to_json()["nodes"]["a"]["cache"] == "never_store"


def test_an_unknown_cache_policy_is_an_error_naming_the_policies(tmp_path):
    from animsynth.graph import registry
    from animsynth.graph.model import NodeSpec
    from animsynth.graph.node import CachePolicy
    from animsynth.runtime.recipe import cache_policy

    with pytest.raises(GraphError, match=r"nodes.a.cache: must be one of "
                                         r"\['default', 'always', 'never_store'\]"):
        Graph(tmp_path).add("a", "toy_const", value=[1.0], cache="sometimes")
    node_type = registry.get("toy_const")
    assert cache_policy(NodeSpec("a", "toy_const", cache="always"), node_type) is CachePolicy.ALWAYS
    with pytest.raises(ValueError, match="node 'a': cache must be one of .* not 'sometimes'"):
        cache_policy(NodeSpec("a", "toy_const", cache="sometimes"), node_type)


def test_many_input_ports_keep_their_order_and_multiple_outputs_are_addressable(tmp_path):
    g = Graph(tmp_path)
    a = g.add("a", "toy_const", value=[1.0, -2.0])
    parts = g.add("parts", "toy_split", x=a)
    g.add("t", "toy_total", xs=[parts["positive"], parts["negative"], a])
    result = Session(g, cache_dir=False).run()
    np.testing.assert_array_equal(result["t"], [2.0, -4.0])
    np.testing.assert_array_equal(result["parts"], [1.0, 0.0])  # bare id: first output


def test_events_report_start_progress_and_finish(tmp_path):
    g = Graph(tmp_path)
    a = g.add("a", "toy_const", value=[1.0])
    g.add("slow", "toy_slow", x=a, seconds=0.01, steps=3)
    events = []
    Session(g, cache_dir=False, callbacks=[events.append]).run()
    kinds = [(type(e).__name__, e.node_id) for e in events]
    assert kinds[:2] == [("NodeStarted", "a"), ("NodeFinished", "a")]
    progress = [e for e in events if isinstance(e, NodeProgress)]
    assert [(p.done, p.total) for p in progress] == [(1, 3), (2, 3), (3, 3)]
    finished = [e for e in events if isinstance(e, NodeFinished)]
    assert [e.status for e in finished] == ["computed", "computed"]
    assert all(e.seconds >= 0 and e.key for e in finished)
    assert isinstance(events[2], NodeStarted)


def test_building_in_python_rejects_mismatched_ports_at_once(tmp_path):
    g = Graph(tmp_path)
    x = g.add("x", "toy_const")
    f = g.add("f", "toy_factor", x=x)
    with pytest.raises(GraphError, match="type mismatch: f.solver gives a Factor"):
        g.add("bad", "toy_scale", x=f)
    with pytest.raises(GraphError, match="unknown parameter of toy_scale.*did you mean 'factor'"):
        g.add("bad", "toy_scale", x=x, factr=2.0)
    with pytest.raises(GraphError, match="above the maximum 100"):
        g.set("f", "x", 1) if False else g.add("s", "toy_scale", x=x, factor=1000.0)
    assert list(g.nodes) == ["x", "f"]


def test_json_round_trip_is_identical(tmp_path):
    text = json.dumps({"animsynth": 1, "nodes": {
        "a": {"type": "toy_const", "params": {"value": [1, 2.5]}},
        "b": {"type": "toy_const"},
        "parts": {"type": "toy_split", "inputs": {"x": "a"}},
        "t": {"type": "toy_total", "inputs": {"xs": ["parts.positive", "b"]}, "cache": "always"},
    }}, indent=2) + "\n"
    (tmp_path / "g.json").write_text(text)
    graph = load_graph(tmp_path / "g.json")
    save_graph(graph, tmp_path / "again.json")
    assert (tmp_path / "again.json").read_text() == text


def test_graph_built_in_python_saves_and_loads_equal(tmp_path):
    graph = chain(tmp_path)
    save_graph(graph, tmp_path / "chain.json")
    loaded = load_graph(tmp_path / "chain.json")
    assert loaded == graph
    assert loaded.base_dir == tmp_path
    np.testing.assert_array_equal(Session(loaded, cache_dir=False).run()["z"], [4.0, 6.0])


BROKEN = """{
  "animsynth": 1,
  "nodes": {
    "a": {"type": "toy_const", "params": {"value": "three"}},
    "b": {"type": "toy_cnst"},
    "s": {"type": "toy_add", "inputs": {"a": "a", "c": "a"}},
    "y": {"type": "toy_scale", "inputs": {"x": "nowhere"}, "params": {"factor": 1000, "fctor": 1}},
    "f": {"type": "toy_factor", "inputs": {"x": "a"}},
    "m": {"type": "toy_scale", "inputs": {"x": "f"}},
    "p": {"type": "toy_scale", "inputs": {"x": "q"}},
    "q": {"type": "toy_scale", "inputs": {"x": "p"}},
    "l": {"type": "toy_load", "params": {"path": "numbrs.txt"}}
  }
}
"""


def test_every_mistake_in_a_graph_file_is_reported_with_its_location(tmp_path):
    (tmp_path / "numbers.txt").write_text("1")
    (tmp_path / "broken.json").write_text(BROKEN)
    with pytest.raises(GraphError) as caught:
        load_graph(tmp_path / "broken.json")
    messages = [str(p) for p in caught.value.problems]
    expected = [
        "line 4: nodes.a.params.value: expected a list, got a string",
        "line 5: nodes.b.type: unknown node type 'toy_cnst' (did you mean 'toy_const'?)",
        "line 6: nodes.s.inputs.c: toy_add has no input 'c'",
        "nodes.s.inputs.b: required input of toy_add is not connected",
        "line 7: nodes.y.params.factor: 1000 is above the maximum 100",
        "line 7: nodes.y.params.fctor: unknown parameter of toy_scale (did you mean 'factor'?)",
        "line 7: nodes.y.inputs.x: refers to 'nowhere', which is not a node of this graph",
        "line 9: nodes.m.inputs.x: type mismatch: f.solver gives a Factor, this input takes a Number",
        "nodes.p.inputs: cycle: p -> q -> p",
        "line 12: nodes.l.params.path: no such file 'numbrs.txt' (did you mean 'numbers.txt'?)",
    ]
    for text in expected:
        assert any(text in m for m in messages), f"{text!r} not in {messages}"
    assert len(messages) == len(expected)


def test_schema_errors_and_bad_json_are_located():
    from pathlib import Path

    from animsynth.graph.fileformat import graph_from_text

    with pytest.raises(GraphError, match="line 1 column 15: not valid JSON"):
        graph_from_text('{"animsynth": }', Path("x.json"))
    with pytest.raises(GraphError, match="unsupported graph format version 2"):
        graph_from_text('{"animsynth": 2, "nodes": {}}', Path("x.json"))
    with pytest.raises(GraphError, match="nodes.a: 'type' is a required property"):
        graph_from_text('{"animsynth": 1, "nodes": {"a": {}}}', Path("x.json"))


def test_a_save_node_may_not_overwrite_an_input_of_the_graph(tmp_path):
    (tmp_path / "numbers.txt").write_text("1")
    g = Graph(tmp_path)
    x = g.add("x", "toy_load", path="numbers.txt")
    g.add("save", "toy_save", x=x, path="numbers.txt")
    with pytest.raises(GraphError, match="would overwrite 'numbers.txt', which nodes.x.params.path"):
        Session(g, cache_dir=False).run()
    assert (tmp_path / "numbers.txt").read_text() == "1"


def test_plan_tells_what_would_recompute_and_why(session):
    first = {i.node_id: i for i in session.plan()}
    assert first["a"].status == "recompute" and first["a"].reason == "not run before"
    assert first["s"].status == "depends"
    session.run()
    assert {i.status for i in session.plan()} == {"cached"}
    session.set("y", "factor", 3.0)
    plan = {i.node_id: i for i in session.plan()}
    assert plan["s"].status == "cached"
    assert plan["y"].status == "recompute"
    assert plan["y"].reason == "parameter factor changed (2.0 -> 3.0)"
    assert plan["z"].status == "depends" and "'y'" in plan["z"].reason
    session.set("y", "factor", 2.0)
    session.set("b", "value", [0.0, 0.0])
    plan = {i.node_id: i for i in session.plan()}
    assert plan["b"].reason == "parameter value changed ([3.0, 4.0] -> [0.0, 0.0])"
    assert plan["c"].status == "cached"


def test_plan_names_the_changed_input(tmp_path):
    session = Session(chain(tmp_path), cache_dir=tmp_path / "cache")
    session.run()
    session.graph.nodes["s"].inputs["b"] = "a"  # rewire: same recipe params, other input
    plan = {i.node_id: i for i in session.plan()}
    assert plan["s"].reason == "input b changed"


def test_memory_cache_evicts_stale_values_then_the_cheapest_to_make_again_per_byte():
    from animsynth.runtime.cache import Entry, MemoryCache

    def entry(nbytes: int) -> Entry:
        return Entry({"out": "h"}, {"out": np.zeros(nbytes // 8)})

    cache = MemoryCache(max_bytes=3_500_000)
    cache.start_run()
    cache.put("factorization", entry(1_000_000), seconds=0.4)  # costly per byte
    cache.put("mapped", entry(1_000_000), seconds=0.001)
    cache.put("blend", entry(1_000_000), seconds=0.001)
    # The next run reads the factorization and the mapped gradients, and replaces the blend.
    cache.start_run()
    cache.load("factorization", {"out": "h"}), cache.load("mapped", {"out": "h"})
    cache.get("blend")  # a lookup of hashes is not a read
    cache.put("new_blend", entry(1_000_000), seconds=0.001)
    held = {k for k in ("factorization", "mapped", "blend", "new_blend") if k in cache}
    assert held == {"factorization", "mapped", "new_blend"}
    # The evicted entry keeps its hashes; its values are gone.
    assert cache.get("blend").hashes == {"out": "h"} and not cache.get("blend").values
    assert cache.load("blend", {"out": "h"}) is None
    # Among values the current run has read, the least recently read goes first.
    cache.put("another", entry(1_000_000), seconds=10.0)
    assert "factorization" not in cache and {"mapped", "new_blend", "another"} <= set(
        k for k in ("mapped", "new_blend", "another") if k in cache)
    assert cache.nbytes <= cache.max_bytes

    # Among values not read in the current run, the cheapest to make per byte goes first.
    cache = MemoryCache(max_bytes=2_500_000)
    cache.start_run()
    cache.put("costly", entry(1_000_000), seconds=1.0)
    cache.put("cheap", entry(1_000_000), seconds=0.001)
    cache.start_run()
    cache.put("new", entry(1_000_000), seconds=0.001)
    assert "costly" in cache and "new" in cache and "cheap" not in cache

    # A value larger than the whole budget is still held, alone, until the next one.
    cache = MemoryCache(max_bytes=1_000)
    cache.put("huge", entry(8_000), seconds=1.0)
    assert "huge" in cache and len(cache) == 1


def test_the_engine_asks_numpy_for_ordinary_pages_unless_the_user_chose(monkeypatch):
    from animsynth.runtime.memory import prefer_small_pages

    monkeypatch.setenv("NUMPY_MADVISE_HUGEPAGE", "1")
    assert prefer_small_pages() is False
    monkeypatch.delenv("NUMPY_MADVISE_HUGEPAGE")
    assert prefer_small_pages() is True


def test_malloc_keeps_freed_memory_unless_the_user_chose(monkeypatch):
    import ctypes
    import os
    import sys

    from animsynth.runtime import memory

    for name in memory.MALLOC_VARIABLES:
        monkeypatch.delenv(name, raising=False)
    calls = []
    monkeypatch.setattr(ctypes, "CDLL", lambda name: type("libc", (), {
        "mallopt": staticmethod(lambda option, value: calls.append((option, value)) or 1)}))
    assert memory.keep_freed_memory() is True
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    assert dict(calls) == {-4: memory.OWN_MAPPINGS, -1: memory.NEVER_TRIM,
                           -2: memory.GROWTH_MARGIN, -8: memory.ARENAS_PER_CORE * cores}
    calls.clear()
    monkeypatch.setenv("MALLOC_TRIM_THRESHOLD_", "65536")  # Dask's nanny sets this one
    assert memory.keep_freed_memory() is False and calls == []
    monkeypatch.delenv("MALLOC_TRIM_THRESHOLD_")
    # A C library without mallopt (macOS, musl builds without it): nothing changes.
    monkeypatch.setattr(ctypes, "CDLL", lambda name: object())
    assert memory.keep_freed_memory() is False
    if sys.platform.startswith("linux"):
        monkeypatch.undo()
        for name in memory.MALLOC_VARIABLES:
            monkeypatch.delenv(name, raising=False)
        assert memory.keep_freed_memory() is True  # glibc takes every setting


def test_a_saved_graph_file_has_the_permissions_the_umask_gives(tmp_path):
    import os
    import stat

    umask = os.umask(0o022)
    try:
        save_graph(Graph(tmp_path), tmp_path / "g.json")
    finally:
        os.umask(umask)
    assert stat.S_IMODE(os.stat(tmp_path / "g.json").st_mode) == 0o644
