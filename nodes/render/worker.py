"""The open3d side of rendering, run as a child process.

``python -m animsynth.nodes.render.worker JOB.npz OUT.npz`` reads the panels
that :func:`animsynth.nodes.render.backend.write_job` wrote, renders each
with open3d's offscreen renderer and writes ``images`` (p, height, width, 3)
uint8 and ``renderer`` (a description) to OUT.npz, atomically. Any failure
is a non-zero exit; a missing Vulkan driver may also kill the process
outright, which is why this runs apart from the engine.

The scene is configured to draw colours verbatim: the unlit shader, no sun,
no image-based light, no shadows and no post-processing (whose tone mapping
would turn white into beige). Antialiasing comes from the default
multisampling. Every panel's mesh is added once, hidden, and shown only for
its own render: replacing the geometry of a scene between renders made
llvmpipe's Vulkan stall for tens of seconds on some meshes here.
"""

from __future__ import annotations

import os
import sys

import numpy as np


def render_job(job: dict) -> tuple[np.ndarray, str]:
    """Render every panel of a job with open3d.

    Parameters
    ----------
    job : mapping of the arrays described in ``backend.write_job``

    Returns
    -------
    images : (p, height, width, 3) uint8 array
    renderer : str, open3d's version
    """
    import open3d as o3d

    rendering = o3d.visualization.rendering
    width, height = (int(v) for v in job["size"])
    renderer = rendering.OffscreenRenderer(width, height)
    scene = renderer.scene
    scene.set_background([1.0, 1.0, 1.0, 1.0])
    scene.scene.enable_sun_light(False)
    scene.scene.enable_indirect_light(False)
    scene.view.set_post_processing(False)
    scene.view.set_shadowing(False)
    scene.view.set_ambient_occlusion(False)
    material = rendering.MaterialRecord()
    material.shader = "defaultUnlit"
    cameras = job["cameras"]
    for i, face_set in enumerate(job["face_set"]):
        faces = job[f"faces_{face_set}"]
        corners = job[f"positions_{i}"][faces].reshape(-1, 3)
        mesh = o3d.geometry.TriangleMesh(
            o3d.utility.Vector3dVector(corners),
            o3d.utility.Vector3iVector(np.arange(len(corners)).reshape(-1, 3)),
        )
        mesh.vertex_colors = o3d.utility.Vector3dVector(
            job[f"colors_{i}"].reshape(-1, 3).astype(np.float64) / 255.0)
        scene.add_geometry(f"panel{i}", mesh, material)
        scene.show_geometry(f"panel{i}", False)
    images = np.empty((len(cameras), height, width, 3), dtype=np.uint8)
    for i, camera in enumerate(cameras):
        eye, center, up, (fov, near, far) = camera[0:3], camera[3:6], camera[6:9], camera[9:12]
        scene.show_geometry(f"panel{i}", True)
        scene.camera.set_projection(fov, width / height, near, far,
                                    rendering.Camera.FovType.Vertical)
        scene.camera.look_at(center, eye, up)
        images[i] = np.asarray(renderer.render_to_image())[..., :3]
        scene.show_geometry(f"panel{i}", False)
    return images, f"open3d {o3d.__version__} offscreen"


def main(argv: list[str]) -> int:
    """Render JOB.npz into OUT.npz; returns the exit code."""
    if len(argv) != 2:
        print("usage: python -m animsynth.nodes.render.worker JOB.npz OUT.npz", file=sys.stderr)
        return 2
    job_path, out_path = argv
    with np.load(job_path) as job:
        images, renderer = render_job(job)
    temporary = f"{out_path}.{os.getpid()}.tmp.npz"
    np.savez(temporary, images=images, renderer=np.array(renderer))
    os.replace(temporary, out_path)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
