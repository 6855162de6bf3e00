"""The ``creature`` and ``creature_markers`` nodes: procedural skinned creatures and their markers."""

from __future__ import annotations

from animsynth.graph import In, Node, Out, Param, register
from animsynth.nodes import types
from animsynth.nodes.kernels.creatures import (
    KINDS,
    MAX_POSITION_VALUES,
    MOTIONS,
    creature_frames,
    creature_landmarks,
    creature_mesh,
    creature_skeleton,
    landmark_markers,
)
from animsynth.nodes.kernels.mesh import Animation


@register
class CreatureNode(Node):
    """A procedural creature: closed mesh, skeleton-driven (or regional) motion, landmarks."""

    type_id = "creature"
    outputs = {
        "animation": Out(types.Animation, doc="the motion over the reference mesh"),
        "mesh": Out(types.Mesh, doc="the reference (rest) mesh: closed, manifold, outward"),
        "landmarks": Out(types.Landmarks, doc="landmark name -> vertex index, for creature_markers"),
    }
    params = {
        "kind": Param("str", "monster", choices=tuple(KINDS), doc="which creature"),
        "motion": Param("str", "default", choices=MOTIONS, doc="; ".join(
            f"{kind}: {', '.join(k.motions)}" for kind, k in KINDS.items())
            + " ('default': the kind's first; 'rest': none)"),
        "frames": Param("int", 48, range=(1, 100000), doc="number of frames"),
        "fps": Param("float", 24.0, range=(1e-3, 1e4), doc="frames per second"),
        "seed": Param("int", 0, range=(0, 2**32 - 1), doc="varies the proportions, reproducibly"),
        "triangles": Param("int", 5000, range=(2000, 2000000),
                           doc="face count to aim for (within ~5% from 3000 up)"),
        "size": Param("float", 1.0, range=(1e-6, 1e6), doc="overall scale (1: about 2 units)"),
        "girth": Param("float", 1.0, range=(0.8, 1.25), doc="thickness of every bone"),
        "variation": Param("float", 0.08, range=(0.0, 0.2),
                           doc="how much the seed varies bone lengths and radii"),
    }

    @classmethod
    def params_problem(cls, params):
        # Positions take 12 bytes a vertex a frame (float32 on disk, twice that in
        # memory), with about half as many vertices as triangles.
        values = params["frames"] * params["triangles"] // 2 * 3
        if values > MAX_POSITION_VALUES:
            return (f"frames x triangles asks for {values:,} coordinates, more than the limit of "
                    f"{MAX_POSITION_VALUES:,} (about 2 GB): fewer frames or triangles")
        return None

    def compute(self, ctx, kind, motion, frames, fps, seed, triangles, size, girth,
                variation):
        ctx.progress(0, 3, "skeleton and surface")
        skeleton = creature_skeleton(kind, seed, size, girth, variation)
        mesh = creature_mesh(skeleton, triangles)
        landmarks = creature_landmarks(kind, skeleton, mesh)
        ctx.progress(1, 3, "skinning and motion")
        positions = creature_frames(kind, motion, skeleton, mesh, landmarks, frames)
        ctx.progress(3, 3, "done")
        return {"animation": Animation(mesh, positions, fps), "mesh": mesh,
                "landmarks": landmarks}


@register
class CreatureMarkersNode(Node):
    """Markers between two creatures from the landmark names they share."""

    type_id = "creature_markers"
    inputs = {"source": In(types.Landmarks, doc="landmarks of the source creature"),
              "target": In(types.Landmarks, doc="landmarks of the target creature")}
    outputs = {"markers": Out(types.Markers, doc="(p, 2) int pairs, source then target vertex")}
    params = {"names": Param("list", None, items="str",
                             doc="landmarks to pair (default: every shared name)")}

    def compute(self, ctx, source, target, names):
        return landmark_markers(source, target, names)
