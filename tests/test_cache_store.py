"""Both cache tiers implement one Store protocol and pass the same conformance test; the
run records live beside the disk cache's entries, not in them."""

from __future__ import annotations

import json
from contextlib import nullcontext

import numpy as np
import pytest

from animsynth.graph.hashing import content_hash
from animsynth.runtime.cache import DiskCache, Entry, MemoryCache, Store
from animsynth.runtime.records import RunRecords

KEY = "cd" + "1" * 30


class Handle:
    """A value a tier may hold in memory but no codec stores (a solver, say)."""


@pytest.fixture(params=["memory", "disk"])
def store(request, tmp_path) -> Store:
    return MemoryCache() if request.param == "memory" else DiskCache(tmp_path / "cache")


def entry_of(values: dict, hashes: dict | None = None) -> Entry:
    hashes = hashes or {port: content_hash(value) for port, value in values.items()}
    return Entry(hashes, values, files={}, warnings=["a note"])


def test_both_tiers_are_stores(store):
    assert isinstance(store, Store)


def test_a_missing_key_is_none(store):
    assert store.get(KEY) is None and store.load(KEY, {"y": "0" * 32}) is None
    store.discard(KEY)  # discarding nothing is no error


def test_an_entry_put_is_looked_up_and_its_values_loaded(store):
    values = {"y": np.arange(6.0).reshape(2, 3), "n": [1, 2.5, "x"]}
    entry = entry_of(values)
    assert store.put(KEY, entry, seconds=0.5) == {"y", "n"}
    found = store.get(KEY)
    assert (found.hashes, found.warnings) == (entry.hashes, ["a note"])
    loaded = store.load(KEY, entry.hashes)
    np.testing.assert_array_equal(loaded["y"], values["y"])
    assert loaded["n"] == values["n"]


def test_values_are_not_loaded_against_other_hashes(store):
    entry = entry_of({"y": np.ones(3)})
    store.put(KEY, entry)
    # The disk discards such an entry, with a warning: its file is not what it promised.
    with pytest.warns(RuntimeWarning) if isinstance(store, DiskCache) else nullcontext():
        assert store.load(KEY, {"y": content_hash(np.zeros(3))}) is None


def test_a_tier_says_which_values_it_keeps(store):
    values = {"y": np.ones(3), "solver": Handle()}
    entry = entry_of(values, {"y": content_hash(values["y"]), "solver": "made-by-" + KEY})
    kept = store.put(KEY, entry)
    loaded = store.load(KEY, entry.hashes)
    assert set(loaded) == kept
    # Memory holds anything; the disk only what its codec can store, the rest stays in memory.
    assert kept == ({"y", "solver"} if isinstance(store, MemoryCache) else {"y"})


def test_a_discarded_entry_is_gone(store):
    entry = entry_of({"y": np.ones(3)})
    store.put(KEY, entry)
    store.discard(KEY)
    assert store.get(KEY) is None and store.load(KEY, entry.hashes) is None


def test_a_disk_entry_outlives_its_cache_object(tmp_path):
    entry = entry_of({"y": np.ones(3)})
    DiskCache(tmp_path).put(KEY, entry)
    again = DiskCache(tmp_path)
    assert again.get(KEY).stored == {"y"}
    np.testing.assert_array_equal(again.load(KEY, entry.hashes)["y"], np.ones(3))


def test_run_records_live_apart_from_the_entries(tmp_path):
    cache, records = DiskCache(tmp_path), RunRecords(tmp_path)
    cache.put(KEY, entry_of({"y": np.ones(3)}))
    recipe = {"key": KEY, "params": {"factor": 2}, "inputs": {}, "files": {}}
    records.write("graph", {"y": recipe, "bad": {"key": 1}})
    assert json.loads((tmp_path / "runs" / "graph.json").read_text())["y"] == recipe
    assert records.read("graph") == {"y": recipe}  # a malformed recipe is dropped
    assert records.read("other") == {}
    assert cache.clear() == 1 and records.read("graph") == {"y": recipe}
    assert records.clear() == 1 and records.read("graph") == {}

