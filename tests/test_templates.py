"""graphs/templates/: graphs meant to run on one's own files through ``--set``.

The files are made here the way a user would bring them: a target mesh as OBJ, a
source animation as NPZ and a marker file, written by our writers from procedural
creatures; the template runs through the CLI in a separate process.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from animsynth.nodes.formats import write_animation, write_mesh
from animsynth.nodes.kernels import creatures
from animsynth.nodes.kernels.mesh import Animation

TEMPLATES = Path(__file__).resolve().parents[1] / "graphs" / "templates"
# The monster's four legs (graphs/monster.json), in the target's units.
LEG_SPHERES = [[0.42, 0.4, 0.2, 0.4], [0.42, 0.4, -0.2, 0.4],
               [-0.58, 0.45, 0.21, 0.4], [-0.58, 0.45, -0.21, 0.4]]


def own_files(folder: Path) -> dict[str, Path]:
    """A monster target (OBJ), a galloping quadruped (NPZ) and markers between them (text)."""
    target_skeleton = creatures.creature_skeleton("monster")
    target = creatures.creature_mesh(target_skeleton, 2000)
    source_skeleton = creatures.creature_skeleton("quadruped")
    source = creatures.creature_mesh(source_skeleton, 2000)
    source_landmarks = creatures.creature_landmarks("quadruped", source_skeleton, source)
    frames = creatures.creature_frames("quadruped", "gallop", source_skeleton, source,
                                       source_landmarks, 12)
    markers = creatures.landmark_markers(
        source_landmarks, creatures.creature_landmarks("monster", target_skeleton, target))
    paths = {"target": folder / "monster.obj", "source": folder / "gallop.npz",
             "markers": folder / "markers.txt"}
    write_mesh(paths["target"], target)
    write_animation(paths["source"], Animation(source, frames, fps=24.0))
    paths["markers"].write_text("# source_vertex target_vertex\n"
                                + "".join(f"{s} {t}\n" for s, t in markers))
    return paths


def run_template(name: str, *sets: str, cwd: Path) -> subprocess.CompletedProcess:
    command = [sys.executable, "-m", "animsynth.runtime.cli", "run", str(TEMPLATES / name),
               "--no-cache", "-q"]
    for assignment in sets:
        command += ["--set", assignment]
    return subprocess.run(command, cwd=cwd, capture_output=True, text=True, timeout=900)


def test_every_template_is_valid_once_its_files_are_set(tmp_path):
    paths = own_files(tmp_path)
    for template in sorted(TEMPLATES.glob("*.json")):
        result = subprocess.run(
            [sys.executable, "-m", "animsynth.runtime.cli", "validate", str(template),
             *[f"--set={node}.path={path}" for node, path in paths.items()]],
            capture_output=True, text=True, timeout=300)
        assert result.returncode == 0, (template.name, result.stdout, result.stderr)


def test_layered_template_runs_on_own_files_and_moves_where_scribbled(tmp_path):
    paths = own_files(tmp_path)
    out = tmp_path / "out" / "mine.npz"
    result = run_template(
        "layered.json",
        *[f"{node}.path={path}" for node, path in paths.items()],
        f"scribble.spheres={json.dumps(LEG_SPHERES)}", "scribble.all=false",
        f"save.path={out}", f"indicator_picture.path={tmp_path / 'out' / 'indicator.png'}",
        cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    assert (tmp_path / "out" / "indicator.png").stat().st_size > 0
    with np.load(out) as npz:
        frames, reference = npz["frames"], npz["reference"]
    assert frames.shape == (12, *reference.shape) and np.isfinite(frames).all()
    moved = np.linalg.norm(frames - reference, axis=2).max(axis=0)  # per vertex, over frames
    spheres = np.array(LEG_SPHERES)
    distance = np.linalg.norm(reference[:, None] - spheres[None, :, :3], axis=2)
    inside = (distance < spheres[:, 3]).any(axis=1)
    far = (distance > 2.5 * spheres[:, 3]).all(axis=1)
    assert inside.sum() > 20 and far.sum() > 20
    legs, elsewhere = np.percentile(moved[inside], 90), np.percentile(moved[far], 90)
    assert legs > 0.02 and legs > 3 * elsewhere, (legs, elsewhere)


def test_layered_template_without_own_files_names_what_to_set(tmp_path):
    result = run_template("layered.json", cwd=tmp_path)
    assert result.returncode == 2
    for node in ("target", "source", "markers"):
        assert f"nodes.{node}.params.path: no such file" in result.stderr + result.stdout


@pytest.mark.parametrize("name", sorted(p.name for p in TEMPLATES.glob("*.json")))
def test_templates_are_documented(name):
    assert name in (TEMPLATES / "README.md").read_text()
