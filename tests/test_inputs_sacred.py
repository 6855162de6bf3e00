"""Inputs are sacred: no run writes over, deletes or adds to a file its graph reads, and
a save node whose files were deleted or edited writes them again.

Each data-loss case is run through the real command line (separate processes) and
checked three ways: validation refuses it naming both nodes, the run exits 2, and the
input files are byte-identical afterwards.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest
from clitools import animsynth
from synthetic import capped_tube

from animsynth.nodes.formats import write_animation, write_mesh
from animsynth.nodes.kernels.mesh import Animation


def tiny_animation(n_frames: int = 3) -> Animation:
    mesh = capped_tube(n_along=4, n_around=6)
    frames = np.stack([mesh.vertices * (1 + 0.1 * i) for i in range(n_frames)])
    return Animation(mesh, frames, 24.0)


def snapshot(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes()
            for p in sorted(folder.rglob("*")) if p.is_file()}


def write_graph(folder: Path, nodes: dict) -> Path:
    path = folder / "g.json"
    path.write_text(json.dumps({"animsynth": 1, "nodes": nodes}))
    return path


@pytest.fixture
def sequence_input(tmp_path) -> Path:
    """A folder ``seq`` of OBJ frames with its reference, as an input."""
    write_animation(tmp_path / "seq" / "tiny-##.obj", tiny_animation())
    return tmp_path / "seq"


def assert_refused(tmp_path: Path, inputs: Path, *needles: str, extra: tuple = ()) -> None:
    before = snapshot(inputs)
    checked = animsynth("validate", "g.json", cwd=tmp_path)
    assert checked.returncode == 2, checked.stdout + checked.stderr
    for needle in needles:
        assert needle in checked.stderr
    ran = animsynth("run", "g.json", "--cache", "cache", *extra, cwd=tmp_path)
    assert ran.returncode == 2, ran.stderr
    assert "Traceback" not in ran.stderr
    assert snapshot(inputs) == before


def test_a_sequence_written_into_the_folder_a_graph_reads_is_refused(tmp_path, sequence_input):
    write_graph(tmp_path, {
        "source": {"type": "load_animation", "params": {"path": "seq"}},
        "out": {"type": "save_animation", "inputs": {"animation": "source"},
                "params": {"path": "seq/tiny-##.obj"}}})
    assert_refused(tmp_path, sequence_input, "nodes.out.params.path", "nodes.source.params.path")


def test_a_sequence_whose_stale_frames_would_delete_inputs_is_refused(tmp_path, sequence_input):
    # A shorter pattern elsewhere that would delete tiny-NN.obj files as stale frames.
    write_graph(tmp_path, {
        "source": {"type": "load_animation", "params": {"path": "seq/tiny-##.obj"}},
        "out": {"type": "save_animation", "inputs": {"animation": "source"},
                "params": {"path": "seq/tiny-#.obj"}}})
    assert_refused(tmp_path, sequence_input, "would overwrite")


def test_save_mesh_onto_a_frame_of_a_folder_input_is_refused(tmp_path, sequence_input):
    write_graph(tmp_path, {
        "source": {"type": "load_animation", "params": {"path": "seq"}},
        "out": {"type": "save_mesh", "inputs": {"mesh": "source.mesh"},
                "params": {"path": "seq/tiny-01.obj"}}})
    assert_refused(tmp_path, sequence_input, "tiny-01.obj", "nodes.source.params.path")


def test_save_mesh_onto_a_file_a_glob_input_matches_is_refused(tmp_path, sequence_input):
    write_graph(tmp_path, {
        "source": {"type": "load_animation", "params": {"path": "seq/*.obj"}},
        "out": {"type": "save_mesh", "inputs": {"mesh": "source.mesh"},
                "params": {"path": "seq/new.obj"}}})  # a new file the glob would read
    assert_refused(tmp_path, sequence_input, "nodes.out.params.path")


def test_an_output_reached_through_a_symlink_is_refused(tmp_path):
    mesh = capped_tube(n_along=4, n_around=6)
    (tmp_path / "in").mkdir()
    write_mesh(tmp_path / "in" / "mesh.obj", mesh)
    (tmp_path / "link.obj").symlink_to(tmp_path / "in" / "mesh.obj")
    write_graph(tmp_path, {
        "mesh": {"type": "load_mesh", "params": {"path": "in/mesh.obj"}},
        "out": {"type": "save_mesh", "inputs": {"mesh": "mesh"}, "params": {"path": "link.obj"}}})
    assert_refused(tmp_path, tmp_path / "in", "nodes.mesh.params.path")


def test_a_report_naming_an_input_file_is_refused(tmp_path):
    mesh = capped_tube(n_along=4, n_around=6)
    (tmp_path / "in").mkdir()
    write_mesh(tmp_path / "in" / "mesh.obj", mesh)
    (tmp_path / "in" / "markers.txt").write_text("0 0\n1 1\n")
    write_graph(tmp_path, {
        "mesh": {"type": "load_mesh", "params": {"path": "in/mesh.obj"}},
        "markers": {"type": "load_markers", "params": {"path": "in/markers.txt"}},
        "out": {"type": "save_mesh", "inputs": {"mesh": "mesh"}, "params": {"path": "o.obj"}}})
    before = snapshot(tmp_path / "in")
    ran = animsynth("run", "g.json", "--no-cache", "--report", "in/markers.txt", cwd=tmp_path)
    assert ran.returncode == 2
    assert "--report" in ran.stderr and "nodes.markers.params.path" in ran.stderr
    assert snapshot(tmp_path / "in") == before
    assert not (tmp_path / "o.obj").exists()  # refused before anything ran


def test_a_cache_folder_inside_an_input_folder_is_refused(tmp_path, sequence_input):
    write_graph(tmp_path, {
        "source": {"type": "load_animation", "params": {"path": "seq"}},
        "out": {"type": "save_animation", "inputs": {"animation": "source"},
                "params": {"path": "out.npz"}}})
    before = snapshot(sequence_input)
    ran = animsynth("run", "g.json", "--cache", "seq/cache", cwd=tmp_path)
    assert ran.returncode == 2 and "cache folder" in ran.stderr, ran.stderr
    assert snapshot(sequence_input) == before


def test_two_outputs_writing_one_file_are_refused(tmp_path):
    write_mesh(tmp_path / "mesh.obj", capped_tube(n_along=4, n_around=6))
    write_graph(tmp_path, {
        "mesh": {"type": "load_mesh", "params": {"path": "mesh.obj"}},
        "a": {"type": "save_mesh", "inputs": {"mesh": "mesh"}, "params": {"path": "o.ply"}},
        "b": {"type": "save_mesh", "inputs": {"mesh": "mesh"}, "params": {"path": "./o.ply"}}})
    checked = animsynth("validate", "g.json", cwd=tmp_path)
    assert checked.returncode == 2 and "nodes.a.params.path" in checked.stderr, checked.stderr


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="needs FIFOs")
def test_a_fifo_as_an_input_is_refused_without_hanging(tmp_path):
    os.mkfifo(tmp_path / "mesh.obj")
    write_graph(tmp_path, {
        "mesh": {"type": "load_mesh", "params": {"path": "mesh.obj"}},
        "out": {"type": "save_mesh", "inputs": {"mesh": "mesh"}, "params": {"path": "o.ply"}}})
    for command in ("validate", "run"):
        result = animsynth(command, "g.json", "--no-cache", cwd=tmp_path) if command == "run" \
            else animsynth(command, "g.json", cwd=tmp_path)
        assert result.returncode == 2 and "FIFO" in result.stderr, result.stderr


def test_a_sequence_output_whose_frames_were_deleted_or_edited_is_written_again(tmp_path):
    write_animation(tmp_path / "anim.npz", tiny_animation(4))
    write_graph(tmp_path, {
        "source": {"type": "load_animation", "params": {"path": "anim.npz"}},
        "out": {"type": "save_animation", "inputs": {"animation": "source"},
                "params": {"path": "out/frame_##.obj"}}})

    def run_and_status() -> str:
        result = animsynth("run", "g.json", "--cache", "cache", "--report", "r.json", cwd=tmp_path)
        assert result.returncode == 0, result.stderr
        records = json.loads((tmp_path / "r.json").read_text())["nodes"]
        return {r["id"]: r["status"] for r in records}["out"]

    assert run_and_status() == "computed"
    clean = snapshot(tmp_path / "out")
    assert run_and_status() == "cached"
    (tmp_path / "out" / "frame_02.obj").unlink()
    assert run_and_status() == "computed"
    assert snapshot(tmp_path / "out") == clean
    with open(tmp_path / "out" / "frame_01.obj", "a") as file:
        file.write("v 0 0 0\n")
    assert run_and_status() == "computed"
    assert snapshot(tmp_path / "out") == clean
