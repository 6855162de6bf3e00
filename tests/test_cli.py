"""The command line as users and outside checks drive it: separate processes, exit codes,
reports, plans, and a disk cache shared between processes."""

from __future__ import annotations

import json
import re
import subprocess
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest
from clitools import animsynth as run_cli

TESTS = Path(__file__).resolve().parent

GRAPH = {"animsynth": 1, "nodes": {
    "a": {"type": "toy_const", "params": {"value": [1, 2]}},
    "b": {"type": "toy_const", "params": {"value": [3, 4]}},
    "s": {"type": "toy_add", "inputs": {"a": "a", "b": "b"}},
    "y": {"type": "toy_scale", "inputs": {"x": "s"}, "params": {"factor": 2}},
    "save": {"type": "toy_save", "inputs": {"x": "y"}, "params": {"path": "out/y.txt"}},
    "c": {"type": "toy_const", "params": {"value": [9]}},
}}


def animsynth(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return run_cli(*args, cwd=cwd, toy_nodes=True)


@pytest.fixture
def graph_file(tmp_path) -> Path:
    (tmp_path / "out").mkdir()
    path = tmp_path / "g.json"
    path.write_text(json.dumps(GRAPH, indent=2))
    return path


def report(tmp_path: Path, *args: str) -> dict[str, str]:
    result = animsynth("run", "g.json", "--cache", "cache", "--report", "r.json", "-q", *args,
                       cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    return {n["id"]: n["status"] for n in json.loads((tmp_path / "r.json").read_text())["nodes"]}


def test_two_processes_share_the_disk_cache_and_recompute_only_downstream(graph_file, tmp_path):
    assert set(report(tmp_path).values()) == {"computed"}
    assert set(report(tmp_path).values()) == {"cached"}
    changed = report(tmp_path, "--set", "y.factor=3")
    assert changed == {"a": "cached", "b": "cached", "s": "cached", "y": "computed",
                       "save": "computed", "c": "cached"}
    assert (tmp_path / "out" / "y.txt").read_text() == "12.0 18.0"


def test_report_has_one_record_per_node_with_the_specified_fields(graph_file, tmp_path):
    report(tmp_path)
    records = json.loads((tmp_path / "r.json").read_text())["nodes"]
    assert [r["id"] for r in records] == ["a", "b", "s", "y", "save", "c"]
    for record in records:
        assert {"id", "type", "status", "seconds", "key"} <= set(record)
        assert isinstance(record["seconds"], float) and len(record["key"]) == 32
    assert records[3]["type"] == "toy_scale"


def test_set_takes_json_and_falls_back_to_a_string(graph_file, tmp_path):
    (tmp_path / "n.txt").write_text("5 6")
    spec = dict(GRAPH, nodes=dict(GRAPH["nodes"], l={"type": "toy_load",
                                                     "params": {"path": "missing.txt"}}))
    graph_file.write_text(json.dumps(spec))
    result = animsynth("run", "g.json", "--no-cache", "-q", "--set", "l.path=n.txt",
                       "--set", "a.value=[0, 0]", cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    assert (tmp_path / "out" / "y.txt").read_text() == "6.0 8.0"


def test_progress_display_lists_every_node(graph_file, tmp_path):
    result = animsynth("run", "g.json", "--no-cache", cwd=tmp_path)
    assert result.returncode == 0
    lines = result.stderr.splitlines()
    assert [line.split()[1] for line in lines[:-1]] == ["a", "b", "s", "y", "save", "c"]
    assert lines[-1].startswith("6 computed in ")


def test_invalid_graph_exits_2_with_every_problem_and_runs_nothing(graph_file, tmp_path):
    spec = json.loads(graph_file.read_text())
    spec["nodes"]["y"]["params"]["factor"] = "big"
    spec["nodes"]["s"]["inputs"]["b"] = "bb"
    spec["nodes"]["zz"] = {"type": "toy_nope"}
    graph_file.write_text(json.dumps(spec, indent=2))
    for command in (["run", "g.json", "--cache", "cache"], ["validate", "g.json"],
                    ["plan", "g.json"]):
        result = animsynth(*command, cwd=tmp_path)
        assert result.returncode == 2
        assert "Traceback" not in result.stderr
        assert "g.json: line 26: nodes.s.inputs.b: refers to 'bb'" in result.stderr
        assert "nodes.y.params.factor: expected a number, got a string" in result.stderr
        assert "nodes.zz.type: unknown node type 'toy_nope'" in result.stderr
        assert "3 problems; nothing was run" in result.stderr
    assert not (tmp_path / "cache").exists()
    assert not (tmp_path / "out" / "y.txt").exists()


def test_bad_set_and_unknown_node_exit_2(graph_file, tmp_path):
    for arg, message in (("y", "expected NODE.PARAM=VALUE"),
                         ("yy.factor=2", "--set yy.factor: no node 'yy' (did you mean 'y'?)"),
                         ("y.factor=-1000", "--set y.factor: -1000 is below the minimum")):
        result = animsynth("run", "g.json", "--no-cache", "--set", arg, cwd=tmp_path)
        assert result.returncode == 2 and message in result.stderr, result.stderr
        assert "Traceback" not in result.stderr
    missing = animsynth("run", "nope.json", cwd=tmp_path)
    assert missing.returncode == 2 and "nope.json: (file): cannot read" in missing.stderr


def test_failing_node_exit_codes(graph_file, tmp_path):
    spec = json.loads(graph_file.read_text())
    spec["nodes"]["bad"] = {"type": "toy_fail", "inputs": {"x": "a"}}
    spec["nodes"]["save"]["inputs"]["x"] = "bad"
    graph_file.write_text(json.dumps(spec))
    result = animsynth("run", "g.json", "--no-cache", "--report", "r.json", cwd=tmp_path)
    assert result.returncode == 2
    assert "node 'bad' (toy_fail): the numbers are unacceptable" in result.stderr
    assert "Traceback" not in result.stderr
    statuses = {n["id"]: n["status"] for n in json.loads((tmp_path / "r.json").read_text())["nodes"]}
    assert statuses["bad"] == "failed" and statuses["save"] == "blocked"
    assert statuses["c"] == "computed"
    assert not (tmp_path / "out" / "y.txt").exists()
    bug = animsynth("run", "g.json", "--no-cache", "--set", "bad.kind=bug", cwd=tmp_path)
    assert bug.returncode == 1 and "RuntimeError: a bug" in bug.stderr


def test_report_and_plan_json_carry_the_statuses_as_plain_strings(graph_file, tmp_path):
    spec = json.loads(graph_file.read_text())
    spec["nodes"]["bad"] = {"type": "toy_fail", "inputs": {"x": "a"}}
    spec["nodes"]["save"]["inputs"]["x"] = "bad"
    graph_file.write_text(json.dumps(spec))
    animsynth("run", "g.json", "--cache", "cache", "--report", "r.json", "-q", cwd=tmp_path)
    text = (tmp_path / "r.json").read_text()
    for status in ("computed", "failed", "blocked"):
        assert f'"status": "{status}"' in text
    animsynth("run", "g.json", "--cache", "cache", "--report", "r.json", "-q", cwd=tmp_path)
    assert '"status": "cached"' in (tmp_path / "r.json").read_text()
    plan = animsynth("plan", "g.json", "--cache", "cache", "--json", "--set", "a.value=[0]",
                     cwd=tmp_path)
    verdicts = {n["id"]: n["verdict"] for n in json.loads(plan.stdout)["nodes"]}
    assert verdicts["a"] == "recompute" and verdicts["s"] == "depends" and verdicts["c"] == "cached"
    assert '"verdict": "recompute"' in plan.stdout


def test_plan_in_a_new_process_says_why(graph_file, tmp_path):
    report(tmp_path)
    result = animsynth("plan", "g.json", "--cache", "cache", "--set", "b.value=[0,0]",
                       cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    rows = {line.split()[0]: line for line in result.stdout.splitlines()}
    assert "cached" in rows["a"] and "cached" in rows["c"]
    assert "recompute" in rows["b"] and "parameter value changed ([3.0, 4.0] -> [0.0, 0.0])" in rows["b"]
    assert "depends" in rows["s"] and "depends" in rows["save"]


def test_nodes_catalog_lists_types_and_documents_one(tmp_path):
    listing = animsynth("nodes", cwd=tmp_path)
    assert listing.returncode == 0 and "toy_scale" in listing.stdout
    one = animsynth("nodes", "toy_scale", cwd=tmp_path)
    assert "factor" in one.stdout and "float, default 1.0, in [-100, 100]" in one.stdout
    assert "x                Number" in one.stdout
    unknown = animsynth("nodes", "toy_scal", cwd=tmp_path)
    assert unknown.returncode == 2 and "did you mean 'toy_scale'" in unknown.stderr


def test_concurrent_processes_writing_one_cache_corrupt_nothing(graph_file, tmp_path):
    spec = {"animsynth": 1, "nodes": {
        f"n{i}": {"type": "toy_scale", "inputs": {"x": "a"}, "params": {"factor": i}}
        for i in range(1, 30)}}
    spec["nodes"] = {"a": {"type": "toy_const", "params": {"value": list(range(1000))}},
                     **spec["nodes"]}
    graph_file.write_text(json.dumps(spec))
    with ThreadPoolExecutor(4) as pool:
        runs = list(pool.map(lambda _: animsynth("run", "g.json", "--cache", "cache", "-q",
                                                 cwd=tmp_path), range(4)))
    assert all(r.returncode == 0 for r in runs), [r.stderr for r in runs]
    # Every entry reads back; a fresh run finds them all.
    statuses = report(tmp_path)
    assert set(statuses.values()) == {"cached"}
    from animsynth.runtime import codec

    for data in (tmp_path / "cache" / "objects").glob("*/*.npz"):
        codec.loads(data.read_bytes())


def test_truncated_cache_entry_is_recomputed_not_fatal(graph_file, tmp_path):
    report(tmp_path)
    for data in (tmp_path / "cache" / "objects").glob("*/*.npz"):
        data.write_bytes(data.read_bytes()[:20])
    for meta in list((tmp_path / "cache" / "objects").glob("*/*.json"))[:2]:
        meta.write_text("{trunc")
    statuses = report(tmp_path, "--set", "y.factor=5")
    assert statuses["y"] == "computed"
    assert (tmp_path / "out" / "y.txt").read_text() == "20.0 30.0"
    np.testing.assert_array_equal(np.loadtxt(tmp_path / "out" / "y.txt"), [20.0, 30.0])


def test_bench_profile_shows_where_a_scribble_change_goes(tmp_path):
    run = animsynth("bench", "--sizes", "dino", "--profile", cwd=tmp_path)
    assert run.returncode == 0, run.stderr
    first = run.stdout.splitlines()[0]
    assert first.startswith("dino: a scribble change took") and "transfer" in first
    assert "Ordered by: internal time" in run.stdout and "cumulative" in run.stdout
    # The kernels, not only the engine: the transfer's solve is the largest cost at every
    # size, and stays among the top functions however busy the machine (a blend kernel
    # did not, at this size, beside two busy loops).
    assert re.search(r"transfer\.py:\d+\(solve\)", run.stdout), run.stdout


def test_bench_measures_a_size_and_writes_the_json_outside_checks_read(tmp_path):
    out = tmp_path / "bench.json"
    run = animsynth("bench", "--sizes", "dino", "--repeats", "1", "--json", str(out), cwd=tmp_path)
    assert run.returncode == 0, run.stderr
    report = json.loads(out.read_text())
    dino = report["sizes"]["dino"]
    assert set(report) == {"machine", "sizes"} and list(report["sizes"]) == ["dino"]
    assert abs(dino["triangles"] - 20000) < 1000 and dino["frames"] == 48
    assert dino["source"] == "procedural"
    seconds = ["warp_s", "correspondence_s", "blend_weights_s", "factorization_s",
               "solve_per_frame_s", "interpolate_per_frame_s", "cold_run_s", "first_frame_s",
               "scribble_change_s",
               "pose_edit_s", "studio_stroke_s", "studio_pose_drag_s", "gif_per_frame_s"]
    assert all(dino[key] > 0 for key in seconds), dino
    assert dino["cold_over_rescribble"] == pytest.approx(dino["cold_run_s"] / dino["scribble_change_s"])
    assert dino["cold_run_s"] > dino["scribble_change_s"] > dino["first_frame_s"]
    assert dino["scribble_change_s"] > dino["pose_edit_s"]
    assert 0 < dino["peak_rss_mb"] < 24 * 1024
    # The table beside the paper's: the paper's Dino blending time is printed with ours.
    assert "dino" in run.stdout and "1.063" in run.stdout


def test_unwritable_report_or_demo_folder_is_one_message_and_exit_2(graph_file, tmp_path):
    run = animsynth("run", str(graph_file), "--no-cache", "--report", str(tmp_path / "no" / "r.json"),
                    cwd=tmp_path)
    assert run.returncode == 2 and "Traceback" not in run.stderr
    assert "--report" in run.stderr and "does not exist" in run.stderr
    assert not (tmp_path / "out" / "y.txt").exists()  # refused before anything ran
    (tmp_path / "a-file").write_text("")
    demo = animsynth("demo", "--out", str(tmp_path / "a-file" / "x"), cwd=tmp_path)
    assert demo.returncode == 2 and "Traceback" not in demo.stderr and "--out" in demo.stderr


def test_version_and_the_cache_command(graph_file, tmp_path):
    version = animsynth("--version", cwd=tmp_path)
    assert version.returncode == 0 and version.stdout.startswith("animsynth 0.")
    report(tmp_path)  # fills ./cache
    info = animsynth("cache", "info", "--cache", "cache", cwd=tmp_path)
    assert info.returncode == 0 and "6 entries" in info.stdout
    cleared = animsynth("cache", "clear", "--cache", "cache", cwd=tmp_path)
    assert cleared.returncode == 0 and "removed 6 entries" in cleared.stdout
    assert not list((tmp_path / "cache" / "objects").glob("*/*.json"))
    assert set(report(tmp_path).values()) == {"computed"}  # nothing cached any more
    (tmp_path / "other.txt").write_text("mine")
    animsynth("cache", "clear", "--cache", ".", cwd=tmp_path)
    assert (tmp_path / "other.txt").read_text() == "mine"  # only the cache's own files go
