"""Choosing a renderer: the numpy rasterizer, or open3d in a worker process.

A picture is a list of :class:`Panel` (a mesh, its corner colours and a
camera) rendered to images of one size. Both renderers get colours already
shaded, so their pictures agree up to edge antialiasing.

The environment variable ``ANIMSYNTH_RENDERER`` picks the renderer:

- ``software`` (the default): :func:`animsynth.nodes.render.raster.rasterize`,
  a numpy z-buffer; 0.4 s for an 800x600 picture of the 17k-face horse here.
- ``open3d``: open3d's offscreen renderer (Filament on Vulkan). A missing
  driver can abort the whole process rather than raise, so it runs in a
  child process (``python -m animsynth.nodes.render.worker JOB.npz OUT.npz``)
  that gets every panel in one file and returns every image in another. If
  the child fails, dies or outlives its time limit, the panels are rendered
  in software instead, the reason is logged, and open3d is not tried again
  in this process (a broken driver stays broken).

Why software is the default: on CPU-only machines open3d draws with Mesa's
llvmpipe, and there (open3d-cpu 0.20, Mesa 22.3) it costs 1.5 s to start and
0.05 to 0.15 s a panel when it works, but it spins for 15 to 120 s of CPU on
some meshes, among them every procedural creature of the demo and small UV
spheres, while the same pictures take well under a second in software.
"""

from __future__ import annotations

import importlib.util
import logging
import os
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from animsynth.nodes.errors import InvalidInput
from animsynth.nodes.render.camera import Camera
from animsynth.nodes.render.raster import rasterize

RENDERER_ENV = "ANIMSYNTH_RENDERER"
RENDERERS = ("software", "open3d")
SOFTWARE = "software (numpy z-buffer)"
# Starting open3d costs ~1.5 s and a panel ~0.15 s at most here; a child far past that is stuck.
WORKER_TIMEOUT = 10.0
WORKER_TIMEOUT_PER_PANEL = 0.5

log = logging.getLogger("animsynth.render")
_open3d_failure: str | None = None  # why open3d failed in this process, once it has


class RendererUnavailable(RuntimeError):
    """open3d cannot render here: the worker failed, died or timed out."""


@dataclass(frozen=True)
class Panel:
    """One mesh seen by one camera.

    Attributes
    ----------
    positions : (n, 3) float array
    faces : (m, 3) int array
    corner_colors : (m, 3, 3) uint8 array, shaded RGB of every face corner
    camera : Camera
    """

    positions: np.ndarray
    faces: np.ndarray
    corner_colors: np.ndarray
    camera: Camera


@dataclass(frozen=True)
class Rendered:
    """Images and the renderer that made them.

    Attributes
    ----------
    images : list of (height, width, 3) uint8 arrays
    renderer : str, e.g. "open3d 0.19.0 offscreen (llvmpipe)" or "software (numpy z-buffer)"
    """

    images: list
    renderer: str


def requested_renderer() -> str:
    """The renderer ``ANIMSYNTH_RENDERER`` asks for, "software" when unset."""
    choice = os.environ.get(RENDERER_ENV, "").strip().lower() or "software"
    if choice not in RENDERERS:
        raise InvalidInput(f"{RENDERER_ENV}={choice!r} is not one of {list(RENDERERS)}")
    return choice


def render_panels(panels: list[Panel]) -> Rendered:
    """Render panels with the renderer the environment asks for, falling back to software.

    Parameters
    ----------
    panels : list of Panel, all of one picture size

    Returns
    -------
    Rendered, one image per panel
    """
    if len({(p.camera.width, p.camera.height) for p in panels}) != 1:
        raise ValueError("all panels of one render must have the same size")
    if requested_renderer() == "open3d":
        try:
            return render_open3d(panels)
        except RendererUnavailable as error:
            log.warning("open3d cannot render here, using the software renderer: %s", error)
    return render_software(panels)


def render_software(panels: list[Panel]) -> Rendered:
    """Render panels with the numpy rasterizer."""
    images = [rasterize(p.positions, p.faces, p.corner_colors, p.camera) for p in panels]
    return Rendered(images, SOFTWARE)


def render_open3d(panels: list[Panel]) -> Rendered:
    """Render panels with open3d in a worker process.

    Raises
    ------
    RendererUnavailable
        the worker failed, died or timed out; also for every later call in this process.
    """
    global _open3d_failure
    if _open3d_failure is None and importlib.util.find_spec("open3d") is None:
        _open3d_failure = "open3d is not installed (pip install open3d-cpu)"
    if _open3d_failure is not None:
        raise RendererUnavailable(_open3d_failure)
    with tempfile.TemporaryDirectory(prefix="animsynth-render-") as folder:
        job, out = Path(folder, "job.npz"), Path(folder, "images.npz")
        write_job(job, panels)
        try:
            images, renderer = _run_worker(job, out, len(panels))
        except RendererUnavailable as error:
            _open3d_failure = str(error)
            raise
    return Rendered(list(images), renderer)


def _run_worker(job: Path, out: Path, n_panels: int) -> tuple[np.ndarray, str]:
    command = [sys.executable, "-m", "animsynth.nodes.render.worker", str(job), str(out)]
    timeout = WORKER_TIMEOUT + WORKER_TIMEOUT_PER_PANEL * n_panels
    try:
        done = subprocess.run(command, capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        raise RendererUnavailable(f"the open3d worker took longer than {timeout:.0f} s") from None
    if done.returncode != 0 or not out.exists():
        last = (done.stderr or done.stdout).strip().splitlines()[-3:]
        raise RendererUnavailable(f"the open3d worker exited with code {done.returncode}: "
                                  + " | ".join(last))
    with np.load(out) as result:
        return result["images"], str(result["renderer"])


def write_job(path: Path, panels: list[Panel]) -> None:
    """Write panels to the worker's input file.

    Keys: ``size`` (2,) width and height; ``cameras`` (p, 12) (see
    ``Camera.to_array``); per panel i ``positions_i`` (n, 3) float64,
    ``colors_i`` (m, 3, 3) uint8, ``faces_j`` with ``face_set[i] = j``: panels
    of one animation share their faces, which are stored once.
    """
    arrays: dict[str, np.ndarray] = {
        "size": np.array([panels[0].camera.width, panels[0].camera.height]),
        "cameras": np.stack([p.camera.to_array() for p in panels]),
    }
    face_sets: dict[int, int] = {}
    face_set = []
    for i, panel in enumerate(panels):
        j = face_sets.setdefault(id(panel.faces), len(face_sets))
        arrays[f"faces_{j}"] = panel.faces
        face_set.append(j)
        arrays[f"positions_{i}"] = panel.positions
        arrays[f"colors_{i}"] = panel.corner_colors
    arrays["face_set"] = np.array(face_set)
    np.savez(path, **arrays)
