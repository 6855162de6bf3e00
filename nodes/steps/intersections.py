"""The ``self_intersections`` node: triangle pairs an animation makes cross, frame by frame."""

from __future__ import annotations

import numpy as np

from animsynth.graph import In, Node, Out, register
from animsynth.nodes import types
from animsynth.nodes.kernels.intersections import animation_intersections, intersecting_pairs, new_pairs
from animsynth.nodes.kernels.mesh import check_mesh


@register
class SelfIntersections(Node):
    """Which faces of an animation pass through each other, frame by frame."""

    type_id = "self_intersections"
    inputs = {"animation": In(types.Animation)}
    outputs = {
        "counts": Out(types.Number, doc="(k,) int: intersecting face pairs in each frame"),
        "pairs": Out(types.Any, doc="(p, 3) int: frame, face, face (smaller id first)"),
        "faces": Out(types.FaceField, doc="(m,) 1.0 on faces that intersect in any frame, "
                                          "else 0.0 (render it with render_field)"),
    }

    def compute(self, ctx, animation):
        faces = animation.reference.faces
        check_mesh(animation.reference.vertices, faces, "animation reference")
        rest = intersecting_pairs(animation.reference.vertices, faces)
        per_frame = animation_intersections(
            animation.frames, faces, lambda done, total: ctx.progress(done, total, "frames"))
        counts = np.array([len(p) for p in per_frame], dtype=np.int64)
        rows = [np.column_stack([np.full(len(p), f), p]) for f, p in enumerate(per_frame)]
        pairs = np.concatenate(rows).astype(np.int64) if rows else np.zeros((0, 3), np.int64)
        involved = np.zeros(len(faces))
        involved[pairs[:, 1:].ravel()] = 1.0
        fresh = np.array([len(new_pairs(p, rest)) for p in per_frame])
        if fresh.any():
            worst = int(np.argmax(fresh))
            ctx.warn(f"the animation intersects itself where its rest pose does not: "
                     f"{int((fresh > 0).sum())} of {len(fresh)} frames, at most {fresh[worst]} "
                     f"new face pairs (frame {worst}); the 'faces' output shows where")
        return {"counts": counts, "pairs": pairs, "faces": involved}
