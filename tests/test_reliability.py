"""What users and machines do to a run: interrupt it, run it twice at once, fill the cache,
take the cache folder away."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import toynodes  # noqa: F401

from animsynth.graph import Graph
from animsynth.runtime import Session, codec

TESTS = Path(__file__).resolve().parent

GRAPH = {"animsynth": 1, "nodes": {
    "a": {"type": "toy_const", "params": {"value": [1, 2, 3, 4]}},
    "slow": {"type": "toy_slow", "inputs": {"x": "a"}, "params": {"seconds": 1.0, "steps": 10}},
    "save": {"type": "toy_save", "inputs": {"x": "slow"},
             "params": {"path": "out/result.txt", "pause": 3.0}},
}}


def start(cwd: Path, *args: str) -> subprocess.Popen:
    env = dict(os.environ, ANIMSYNTH_PLUGINS="toynodes",
               PYTHONPATH=os.pathsep.join([str(TESTS), os.environ.get("PYTHONPATH", "")]))
    return subprocess.Popen([sys.executable, "-m", "animsynth.runtime.cli", *args], cwd=cwd,
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


@pytest.fixture
def folder(tmp_path) -> Path:
    (tmp_path / "out").mkdir()
    (tmp_path / "g.json").write_text(json.dumps(GRAPH))
    return tmp_path


def wait_for_line(process: subprocess.Popen, text: str, timeout: float = 60) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        line = process.stderr.readline()
        if text in line:
            return
        if not line and process.poll() is not None:
            break
    raise AssertionError(f"{text!r} never appeared")


def cache_entries_read_back(cache: Path) -> int:
    entries = list(cache.glob("objects/*/*.json"))
    for meta in entries:
        json.loads(meta.read_text())
        codec.loads(meta.with_suffix(".npz").read_bytes())
    return len(entries)


@pytest.mark.parametrize("sig, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_interrupted_run_leaves_no_partial_file_and_the_next_run_resumes(folder, sig, code):
    run = start(folder, "run", "g.json", "--cache", "cache")
    wait_for_line(run, "+ slow")  # slow finished; save is writing its first half
    time.sleep(0.5)
    run.send_signal(sig)
    assert run.wait(timeout=30) == code
    assert "interrupted" in run.stderr.read()
    assert list((folder / "out").iterdir()) == []  # no result, no temp file
    assert cache_entries_read_back(folder / "cache") == 2  # a and slow, whole
    again = start(folder, "run", "g.json", "--cache", "cache", "--report", "r.json",
                  "--set", "save.pause=0")
    assert again.wait(timeout=60) == 0
    statuses = {n["id"]: n["status"] for n in json.loads((folder / "r.json").read_text())["nodes"]}
    assert statuses == {"a": "cached", "slow": "cached", "save": "computed"}
    assert (folder / "out" / "result.txt").read_text() == "2.0 3.0 4.0 5.0"


def test_two_runs_at_once_on_one_cache_agree(folder):
    spec = json.loads((folder / "g.json").read_text())
    spec["nodes"]["save"]["params"]["pause"] = 0.0
    for name in ("one", "two"):
        spec["nodes"]["save"]["params"]["path"] = f"out/{name}.txt"
        (folder / f"{name}.json").write_text(json.dumps(spec))
    runs = [start(folder, "run", f"{name}.json", "--cache", "cache", "-q") for name in ("one", "two")]
    assert [r.wait(timeout=60) for r in runs] == [0, 0]
    assert (folder / "out" / "one.txt").read_text() == (folder / "out" / "two.txt").read_text()
    assert cache_entries_read_back(folder / "cache") >= 3


def test_unwritable_cache_folder_falls_back_to_memory_with_a_warning(folder):
    (folder / "not-a-folder").write_text("")
    spec = json.loads((folder / "g.json").read_text())
    spec["nodes"]["save"]["params"]["pause"] = 0.0
    (folder / "g.json").write_text(json.dumps(spec))
    run = start(folder, "run", "g.json", "--cache", "not-a-folder/cache")
    assert run.wait(timeout=60) == 0
    stderr = run.stderr.read()
    assert "not-a-folder/cache' is not writable" in stderr and "caching in memory only" in stderr
    assert "Traceback" not in stderr
    assert (folder / "out" / "result.txt").exists()


def test_disk_cache_stays_within_its_limit_over_many_runs(tmp_path):
    limit = 60_000
    sizes = []
    for i in range(25):
        g = Graph(tmp_path)
        a = g.add("a", "toy_const", value=list(np.arange(1000.0) + i))  # 8 kB a value
        g.add("b", "toy_scale", x=a, factor=2.0)
        Session(g, cache_dir=tmp_path / "cache", disk_bytes=limit).run()
        sizes.append(sum(p.stat().st_size for p in (tmp_path / "cache" / "objects").rglob("*")
                         if p.is_file()))
    assert max(sizes) <= limit
    assert sizes[-1] > limit / 2  # it holds what fits, not nothing
    # The newest entries are the ones kept.
    latest = Graph(tmp_path)
    latest.add("a", "toy_const", value=list(np.arange(1000.0) + 24))
    assert Session(latest, cache_dir=tmp_path / "cache", disk_bytes=limit).run().statuses == {
        "a": "cached"}
