"""What the studio's and the picking kernels' tests share: small meshes and cameras,
and studio models over the demo graph.

A studio model over ``graphs/monster.json`` costs a run of the graph (about
4 s). The tests therefore build one *template* run (the ``studio_template``
fixture of conftest.py) and give every test a model of its own over a fresh
copy of the graph, whose memory cache starts with the template's entries
(:class:`ForkedMemory`): its first run finds everything cached, and what an
edit computes stays in that test's model. No test sees another's edits.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Any

import numpy as np

from animsynth.apps.studio import StudioModel
from animsynth.graph import load_graph
from animsynth.nodes.kernels.camera import Camera, camera_at
from animsynth.nodes.kernels.picking import brush_faces
from animsynth.runtime.cache import Entry, MemoryCache
from animsynth.runtime.session import Session

ROOT = Path(__file__).resolve().parents[1]
MONSTER = ROOT / "graphs" / "monster.json"
# Where the monster's front left leg is, and a radius that covers most of it.
FRONT_LEFT_LEG = (np.array([0.42, 0.4, 0.2]), 0.3)
# OpenCV's camera frame seen from above: camera x is world x, camera y (down the
# screen) is world -y, the camera looks down world -z.
LOOKING_DOWN = np.diag([1.0, -1.0, -1.0])


# -- meshes and cameras ---------------------------------------------------------------------

def grid(n: int = 4) -> tuple[np.ndarray, np.ndarray]:
    """An n x n grid of unit squares in the z = 0 plane, two triangles a square, normals +z."""
    xs, ys = np.meshgrid(np.arange(n + 1.0), np.arange(n + 1.0), indexing="ij")
    vertices = np.column_stack([xs.ravel(), ys.ravel(), np.zeros(xs.size)])
    faces = []
    for i in range(n):
        for j in range(n):
            a, b = i * (n + 1) + j, (i + 1) * (n + 1) + j
            faces += [[a, b, b + 1], [a, b + 1, a + 1]]
    return vertices, np.array(faces)


def looking_down(height: float = 10.0, centre: tuple[float, float] = (2.0, 2.0),
                 size: int = 100) -> Camera:
    """A camera above ``centre`` at ``height`` looking straight down (-z) on a square
    picture of ``size`` pixels: x to the right, world +y up the screen."""
    return camera_at(np.array([*centre, height]), LOOKING_DOWN, 40.0, size, size)


# -- models over the demo graph ---------------------------------------------------------------

class ForkedMemory(MemoryCache):
    """A memory cache that starts with another's entries and never writes to it.

    Lookups and reads fall through to ``template`` where this cache has
    nothing; everything put goes here. The template is only read, so models
    forked from one template run do not see each other's edits (entries are
    keyed by recipe, so a template entry is what this cache would have
    computed for that key).
    """

    def __init__(self, template: MemoryCache) -> None:
        super().__init__(template.max_bytes)
        self.template = template

    def get(self, key: str) -> Entry | None:
        own = super().get(key)
        return own if own is not None else self.template.get(key)

    def load(self, key: str, hashes: dict[str, str]) -> dict[str, Any] | None:
        own = super().load(key, hashes)
        return own if own is not None else self.template.load(key, hashes)


def forked_session(path: Path, template: StudioModel | None = None) -> Session:
    """A memory-only session over the graph file, forked from ``template``'s run when given."""
    session = Session(load_graph(path), cache_dir=False)
    if template is not None:
        session.memory = ForkedMemory(template.session.memory)
    return session


def monster_session(folder: Path, template: StudioModel | None = None) -> Session:
    """A session over a fresh copy of monster.json in ``folder`` (which the studio may
    write to), memory only; forked from ``template``'s run when given."""
    shutil.copy(MONSTER, folder / "monster.json")
    return forked_session(folder / "monster.json", template)


# The monster's nodes that make a plain transfer of the legs' source onto it: no layer.
PLAIN_NODES = ("monster", "legs_source", "legs_gradients", "legs_markers", "legs_warp",
               "legs_correspondence", "legs_mapped", "transfer_system", "animation")


def plain_monster(folder: Path) -> Path:
    """``folder/plain.json``: the quadruped's gallop transferred onto the monster, no
    scribble or layer node (a graph like graphs/horse-camel.json, on the template's
    meshes, so that a forked session finds its values cached)."""
    nodes = json.loads(MONSTER.read_text())["nodes"]
    plain = {node_id: nodes[node_id] for node_id in PLAIN_NODES}
    plain["animation"] = {**plain["animation"], "inputs": {"system": "transfer_system",
                                                            "gradients": "legs_mapped"}}
    path = folder / "plain.json"
    path.write_text(json.dumps({"animsynth": 1, "nodes": plain}, indent=1))
    return path


def monster_model(folder: Path, template: StudioModel | None = None) -> StudioModel:
    """A studio model over a fresh copy of monster.json, run (see :func:`monster_session`)."""
    model = StudioModel(monster_session(folder, template))
    model.run()
    return model


def ray_onto(model: StudioModel, face: int) -> tuple[np.ndarray, np.ndarray]:
    """A ray that arrives at a target face's centroid along its normal, from just outside."""
    mesh = model.target_mesh()
    a, b, c = mesh.vertices[mesh.faces[face]]
    normal = np.cross(b - a, c - a)
    normal /= np.linalg.norm(normal)
    centre = (a + b + c) / 3
    return centre + 1e-3 * normal, -normal


def computed(edit: Any) -> set[str]:
    """The nodes the run after an edit computed."""
    return {n for n, status in edit.result.statuses.items() if status == "computed"}


def part_at(model: StudioModel, layer: str, ball: tuple[np.ndarray, float]) -> np.ndarray:
    """The faces of the stiff part of a layer's partition that most faces within a ball
    (centre, radius) on the target belong to."""
    mesh = model.target_mesh()
    parts = model.value(model.chains[layer].partition).parts
    near = brush_faces(mesh.vertices, mesh.faces, *ball)
    return np.flatnonzero(parts == np.bincount(parts[near][parts[near] >= 0]).argmax())


def largest_part(model: StudioModel, layer: str) -> np.ndarray:
    """The faces of the largest stiff part of a layer's partition."""
    parts = model.value(model.chains[layer].partition).parts
    return np.flatnonzero(parts == np.bincount(parts[parts >= 0]).argmax())

