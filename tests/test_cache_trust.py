"""A shared disk cache cannot be poisoned: what it loads is checked against the content
hashes its entry promised, and damaged entries or run records are discarded (a
recomputation), never a crash. Separate processes, as users share caches."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from test_cli import GRAPH, animsynth

from animsynth.runtime import codec


@pytest.fixture
def cached_run(tmp_path) -> dict[str, str]:
    """The toy graph run once into ``cache``; its recipe keys by node."""
    (tmp_path / "out").mkdir()
    (tmp_path / "g.json").write_text(json.dumps(GRAPH, indent=2))
    return run(tmp_path)[1]


def run(tmp_path: Path, *args: str) -> tuple[dict[str, str], dict[str, str], str]:
    result = animsynth("run", "g.json", "--cache", "cache", "--report", "r.json", *args,
                       cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    assert "Traceback" not in result.stderr
    records = json.loads((tmp_path / "r.json").read_text())["nodes"]
    return ({r["id"]: r["status"] for r in records}, {r["id"]: r["key"] for r in records},
            result.stderr)


def entry_files(tmp_path: Path, key: str) -> tuple[Path, Path]:
    folder = tmp_path / "cache" / "objects" / key[:2]
    return folder / f"{key}.json", folder / f"{key}.npz"


def test_a_value_replaced_under_its_key_is_detected_and_recomputed(tmp_path, cached_run):
    _, values = entry_files(tmp_path, cached_run["s"])
    stored = codec.loads(values.read_bytes())
    values.write_bytes(codec.dumps({"sum": stored["sum"] + 5.0}))  # valid, but not its value
    statuses, _, stderr = run(tmp_path, "--set", "y.factor=3")  # y reads s's value
    assert "does not hold what its hashes say" in stderr
    assert statuses["s"] == "computed" and statuses["y"] == "computed"
    assert (tmp_path / "out" / "y.txt").read_text() == "12.0 18.0"  # the clean result
    poisoned_again = codec.loads(values.read_bytes())["sum"]
    assert np.array_equal(poisoned_again, stored["sum"])  # the entry was rewritten clean


@pytest.mark.parametrize("damage", ["nested_json", "huge_array_header", "missing_port",
                                    "wrong_types", "not_an_archive"])
def test_a_damaged_entry_is_discarded_and_recomputed(tmp_path, cached_run, damage):
    meta, values = entry_files(tmp_path, cached_run["s"])
    if damage == "nested_json":
        meta.write_text("[" * 100_000 + "]" * 100_000)
    elif damage == "missing_port":
        meta.write_text(json.dumps({"hashes": {"other": "0" * 32}, "files": {}}))
    elif damage == "wrong_types":
        meta.write_text(json.dumps({"hashes": {"sum": 5}, "files": {"x": "y"}}))
    elif damage == "not_an_archive":
        values.write_bytes(b"PK\x03\x04" + b"\x00" * 64)
    else:  # an array header claiming 8 TB in an archive of a few hundred bytes
        data = bytearray(values.read_bytes())
        header = b"'shape': ("
        at = data.index(header) + len(header)
        end = data.index(b")", at)
        claimed = b"1000000000000,"
        data[at:end] = claimed.ljust(end - at, b" ")[: end - at] if end - at >= len(claimed) \
            else claimed
        values.write_bytes(bytes(data))
    statuses, _, _ = run(tmp_path, "--set", "y.factor=3")
    assert statuses["y"] == "computed"
    assert (tmp_path / "out" / "y.txt").read_text() == "12.0 18.0"


@pytest.mark.parametrize("record", ['{"s": {"key": 1}}', '{"s": [1, 2]}', "[" * 50_000,
                                    '{"y": {"key": "k", "params": 3, "inputs": {}, "files": {}}}',
                                    '"text"'])
def test_damaged_run_records_do_not_break_plan_or_run(tmp_path, cached_run, record):
    for path in (tmp_path / "cache" / "runs").glob("*.json"):
        path.write_text(record)
    planned = animsynth("plan", "g.json", "--cache", "cache", "--set", "y.factor=4", cwd=tmp_path)
    assert planned.returncode == 0, planned.stderr
    assert "Traceback" not in planned.stderr
    statuses, _, _ = run(tmp_path, "--set", "y.factor=4")
    assert statuses["y"] == "computed"
    assert (tmp_path / "out" / "y.txt").read_text() == "16.0 24.0"
