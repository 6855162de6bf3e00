"""Runs and sweeps on Dask's distributed scheduler (issue 13): the same files and the same
statuses as a local run, shared nodes computed once, failures kept to their variant."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path

import pytest
from clitools import WATCHDOG_S, animsynth

pytest.importorskip("distributed", reason="the Dask backend needs dask.distributed")

MONSTER = Path(__file__).resolve().parents[1] / "graphs" / "monster.json"
SPHERES = [[[-0.1, 1.55, 0.85, r], [-0.1, 1.55, -0.85, r]] for r in (0.45, 0.55, 0.65, 0.75)] + [
    [[-0.1, 1.55, 0.85, 0.65]], [[-0.1, 1.55, -0.85, 0.65]]]


def outputs(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted((folder / "out").iterdir())}


def report(path: Path) -> dict[str, str]:
    return {n["id"]: n["status"] for n in json.loads(path.read_text())["nodes"]}


@pytest.fixture(scope="module")
def local_monster(tmp_path_factory) -> dict[str, bytes]:
    """graphs/monster.json run locally: its output files (read only by the tests)."""
    folder = tmp_path_factory.mktemp("local")
    (folder / "monster.json").write_text(MONSTER.read_text())
    ran = animsynth("run", "monster.json", "--cache", "cache", "-q", cwd=folder)
    assert ran.returncode == 0, ran.stderr
    return outputs(folder)


def test_monster_on_dask_writes_the_local_run_files_and_a_rerun_computes_nothing(
        tmp_path, local_monster):
    (tmp_path / "monster.json").write_text(MONSTER.read_text())
    ran = animsynth("run", "monster.json", "--dask", "--workers", "2", "--cache", "cache",
                    "--report", "first.json", cwd=tmp_path)
    assert ran.returncode == 0, ran.stderr
    assert "Dask dashboard at http" in ran.stderr
    assert outputs(tmp_path) == local_monster  # byte for byte
    first = report(tmp_path / "first.json")
    graph_nodes = json.loads(MONSTER.read_text())["nodes"]
    assert set(first) == set(graph_nodes) and set(first.values()) == {"computed"}
    again = animsynth("run", "monster.json", "--dask", "--workers", "2", "--cache", "cache",
                      "--report", "second.json", "-q", cwd=tmp_path)
    assert again.returncode == 0, again.stderr
    assert set(report(tmp_path / "second.json").values()) == {"cached"}


def sweep_graph(folder: Path) -> None:
    """monster.json saving only its animation, to out/{variant}.npz."""
    graph = json.loads(MONSTER.read_text())
    sinks = [n for n, node in graph["nodes"].items() if "path" in node.get("params", {})]
    for node_id in sinks:
        if node_id != "save_npz":
            del graph["nodes"][node_id]
    graph["nodes"]["save_npz"]["params"]["path"] = "out/{variant}.npz"
    (folder / "g.json").write_text(json.dumps(graph))


def test_a_sweep_on_dask_computes_what_variants_share_once(tmp_path):
    sweep_graph(tmp_path)
    variants = {f"v{i}": {"wings_scribble.spheres": s} for i, s in enumerate(SPHERES)}
    (tmp_path / "s.json").write_text(json.dumps({"variants": variants}))
    ran = animsynth("sweep", "g.json", "s.json", "--dask", "--workers", "2", "--cache", "cache",
                    "--report", "r.json", cwd=tmp_path)
    assert ran.returncode == 0, ran.stderr
    assert "6 of 6 variants ok" in ran.stderr
    records = json.loads((tmp_path / "r.json").read_text())["variants"]
    computed = Counter(n["id"] for v in records for n in v["nodes"] if n["status"] == "computed")
    shared = [n for n in json.loads((tmp_path / "g.json").read_text())["nodes"]
              if n.rsplit("_", 1)[-1] in ("warp", "correspondence", "indicator", "partition")]
    assert len(shared) == 12
    assert all(computed[n] == 1 for n in shared), {n: computed[n] for n in shared}
    assert computed["wings_selection"] == 6  # what the variants do not share, each its own
    for name, sets in variants.items():
        single = animsynth("run", "g.json", "--cache", "single-cache", "-q",
                           "--set", f"wings_scribble.spheres={json.dumps(sets['wings_scribble.spheres'])}",
                           "--set", f"save_npz.path=out/single-{name}.npz", cwd=tmp_path)
        assert single.returncode == 0, single.stderr
        assert (tmp_path / "out" / f"{name}.npz").read_bytes() == \
            (tmp_path / "out" / f"single-{name}.npz").read_bytes(), name


def test_a_bad_variant_fails_alone_with_its_message(tmp_path):
    sweep_graph(tmp_path)
    (tmp_path / "s.json").write_text(json.dumps({
        "variants": {"slow": {"legs.speed": 0.5}, "bad": {"legs.speed": -1}},
        "grid": {"arms.start": [0, 6]}}))
    ran = animsynth("sweep", "g.json", "s.json", "--cache", "cache", "--report", "r.json", "-q",
                    cwd=tmp_path)
    assert ran.returncode == 1, ran.stderr
    assert "3 of 4 variants ok" in ran.stderr and "Traceback" not in ran.stderr
    records = {v["name"]: v for v in json.loads((tmp_path / "r.json").read_text())["variants"]}
    assert set(records) == {"slow", "bad", "start=0", "start=6"}
    assert records["bad"]["status"] == "failed" and "legs.speed" in records["bad"]["error"]
    for name in ("slow", "start=0", "start=6"):
        assert records[name]["status"] == "ok"
        assert (tmp_path / "out" / f"{name}.npz").is_file()
    assert not (tmp_path / "out" / "bad.npz").exists()


def test_a_sweep_refuses_variants_that_write_one_file(tmp_path):
    (tmp_path / "g.json").write_text(MONSTER.read_text())
    (tmp_path / "s.json").write_text(json.dumps({"grid": {"arms.start": [0, 6]}}))
    ran = animsynth("sweep", "g.json", "s.json", "--no-cache", cwd=tmp_path)
    assert ran.returncode == 2 and "{variant}" in ran.stderr and "Traceback" not in ran.stderr


def test_dask_refuses_a_memory_only_cache(tmp_path):
    (tmp_path / "monster.json").write_text(MONSTER.read_text())
    ran = animsynth("run", "monster.json", "--dask", "--no-cache", cwd=tmp_path)
    assert ran.returncode == 2 and "disk cache" in ran.stderr


def test_a_worker_killed_mid_run_leaves_a_finished_run_or_a_clear_failure(tmp_path, local_monster):
    from distributed import Client, LocalCluster

    (tmp_path / "monster.json").write_text(MONSTER.read_text())
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                      dashboard_address=":0") as cluster, Client(cluster) as client:
        pids = list(client.run(os.getpid).values())
        run = subprocess.Popen([sys.executable, "-m", "animsynth.runtime.cli", "run",
                                "monster.json", "--dask", cluster.scheduler_address,
                                "--cache", "cache", "-q"], cwd=tmp_path,
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        objects = tmp_path / "cache" / "objects"
        deadline = time.monotonic() + WATCHDOG_S
        # Mid-run: some nodes are in the cache, the animation is not yet written.
        while run.poll() is None and time.monotonic() < deadline and (
                not objects.is_dir() or sum(1 for _ in objects.rglob("*.json")) < 8):
            time.sleep(0.05)
        assert run.poll() is None, "the run ended before a worker could be killed"
        os.kill(pids[0], signal.SIGKILL)
        _, stderr = run.communicate(timeout=WATCHDOG_S)
    assert "Traceback" not in stderr
    if run.returncode == 0:
        assert outputs(tmp_path) == local_monster
    else:
        assert run.returncode == 2 and "worker" in stderr, stderr
    # The cache stays readable: a local run on it finishes with the local run's files.
    again = animsynth("run", "monster.json", "--cache", "cache", "-q", cwd=tmp_path)
    assert again.returncode == 0, again.stderr
    assert outputs(tmp_path) == local_monster
