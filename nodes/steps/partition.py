"""The ``partition`` node: stiff parts of the target from the mapped flexibility (3.2.1)."""

from __future__ import annotations

import numpy as np

from animsynth.graph import In, Node, Out, Param, register
from animsynth.nodes import types
from animsynth.nodes.kernels.partition import (
    GAMMA,
    SCALES,
    Partition,
    flexibility_threshold,
    stiff_parts,
    target_flexibility,
)


@register
class PartitionNode(Node):
    """Stiff and flexible partitions of the target (3.2.1), from the source's flexibility."""

    type_id = "partition"
    version = 2  # gamma relative to the 98th percentile
    inputs = {"flexibility": In(types.FaceField, doc="the source's (indicator node)"),
              "correspondence": In(types.Correspondence),
              "mesh": In(types.Mesh, doc="the target")}
    outputs = {"partition": Out(types.Partition)}
    params = {"gamma": Param("float", GAMMA, range=(0.0, 10.0),
                             doc="adjacent faces both below gamma x scale merge into a stiff part"),
              "scale": Param("str", SCALES[0], choices=SCALES,
                             doc="what gamma is a fraction of: the 98th percentile of the "
                             "target's flexibility, or its maximum (the paper's, with gamma 0.1)")}

    def compute(self, ctx, flexibility, correspondence, mesh, gamma, scale):
        target = target_flexibility(correspondence, flexibility)
        parts = stiff_parts(mesh.faces, target, flexibility_threshold(target, gamma, scale))
        sizes = np.bincount(parts[parts >= 0])
        if len(sizes) == 0:
            ctx.warn("no stiff part: every face is flexible, so no scribble can select "
                     "anything; raise gamma")
        elif sizes.max() > 0.9 * len(parts):
            ctx.warn(f"one stiff part holds {sizes.max() / len(parts):.0%} of the faces, so "
                     "a scribble selects it whole or not at all; lower gamma to cut it")
        return Partition(parts, target)
