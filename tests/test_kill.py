"""``kill -9`` at any moment of a run leaves nothing behind: the next run removes the
killed run's temporary files and staging folders and writes outputs byte-identical to
an uninterrupted run's.

The moments are chosen by what is on disk (a staging folder, a temporary file, the
first output), not by the clock, so the test means the same on a busy machine.
"""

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
from synthetic import capped_tube

from animsynth.nodes.formats import write_animation
from animsynth.nodes.kernels.mesh import Animation

NODES = {
    "source": {"type": "load_animation", "params": {"path": "../anim.npz"}},
    "sequence": {"type": "save_animation", "inputs": {"animation": "source"},
                 "params": {"path": "out/frames/frame_###.obj"}},
    "glb": {"type": "save_animation", "inputs": {"animation": "source"},
            "params": {"path": "out/anim.glb"}},
    "strip": {"type": "render_filmstrip", "inputs": {"animation": "source"},
              "params": {"path": "out/strip.png", "frames": 4, "width": 160, "height": 120}},
}


@pytest.fixture(scope="module")
def animation_file(tmp_path_factory) -> Path:
    """A 24-frame animation of a 20k-vertex tube: writing its OBJ sequence takes a while."""
    folder = tmp_path_factory.mktemp("kill")
    mesh = capped_tube(n_along=160, n_around=120)
    t = np.linspace(0, 1, 24)[:, None, None]
    frames = mesh.vertices[None] * (1 + 0.2 * t * np.array([1.0, 0.5, 0.0]))
    write_animation(folder / "anim.npz", Animation(mesh, frames, 24.0))
    return folder / "anim.npz"


def project(root: Path) -> Path:
    (root / "g.json").parent.mkdir(parents=True, exist_ok=True)
    (root / "g.json").write_text(json.dumps({"animsynth": 1, "nodes": NODES}))
    return root


def start_run(root: Path) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "animsynth.runtime.cli", "run", "g.json",
                             "--cache", "cache", "-q"], cwd=root,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)


def outputs(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root / "out")): p.read_bytes()
            for p in sorted((root / "out").rglob("*")) if p.is_file()}


def strays(root: Path) -> list[str]:
    return [str(p.relative_to(root)) for p in root.rglob("*")
            if p.name.startswith(".animsynth-staging-") or p.name.endswith(".tmp")]


def wait_for(condition, process: subprocess.Popen, watchdog_s: float = 600.0) -> bool:
    """Poll until ``condition()`` holds (True) or the run ends first (False)."""
    deadline = time.monotonic() + watchdog_s  # a watchdog only: the test waits on files
    while time.monotonic() < deadline:
        if condition():
            return True
        if process.poll() is not None:
            return False
        time.sleep(0.002)
    raise AssertionError("the run neither reached the moment nor ended")


MOMENTS = {
    "staging a sequence": lambda out: any(out.glob("frames/.animsynth-staging-*/*.obj")),
    "frames half moved": lambda out: len(list(out.glob("frames/frame_*.obj"))) >= 5,
    "writing the glb": lambda out: any(out.glob(".anim.glb.*.tmp")),
    "writing the picture": lambda out: any(out.glob(".strip.png.*.tmp")) or (out / "strip.png").exists(),
}


@pytest.fixture(scope="module")
def clean_outputs(animation_file, tmp_path_factory) -> dict[str, bytes]:
    root = project(animation_file.parent / "clean")
    process = start_run(root)
    _, stderr = process.communicate(timeout=600)
    assert process.returncode == 0, stderr.decode()
    return outputs(root)


@pytest.mark.parametrize("moment", list(MOMENTS))
def test_a_run_killed_at_any_moment_leaves_no_stray_file_and_the_rerun_matches(
        animation_file, clean_outputs, moment):
    root = project(animation_file.parent / moment.replace(" ", "-"))
    process = start_run(root)
    reached = wait_for(lambda: MOMENTS[moment](root / "out"), process)
    if reached:
        os.kill(process.pid, signal.SIGKILL)
    process.wait(timeout=600)
    if moment == "staging a sequence":  # long enough to be caught on any machine
        assert reached and strays(root), "the run was not killed mid-sequence"
    rerun = start_run(root)
    _, stderr = rerun.communicate(timeout=600)
    assert rerun.returncode == 0, stderr.decode()
    assert strays(root) == []
    assert outputs(root) == clean_outputs
