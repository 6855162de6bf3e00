"""Per-face fields for pictures and files, from the values that are per face already.

The heat-map picture (``render_field``) and the coloured PLY (``save_mesh``)
take a FaceField. The indicator gives one; blending weights (Eq. 5) and a
partition's target flexibility (3.2.1) are per-face values too, under their
own port types so that they cannot be wired where they mean something else.
This node is the explicit conversion for showing them.
"""

from __future__ import annotations

import numpy as np

from animsynth.graph import In, Node, Out, register
from animsynth.nodes import types
from animsynth.nodes.kernels.errors import InvalidInput


@register
class FaceFieldOf(Node):
    """A face field to show: blending weights, or the target flexibility of a partition."""

    type_id = "face_field"
    inputs = {"weights": In(types.Weights, optional=True, doc="blending weights (blend_weights)"),
              "partition": In(types.Partition, optional=True,
                              doc="its target flexibility, the field its stiff parts were cut from")}
    outputs = {"field": Out(types.FaceField, doc="(m,) values in [0, 1]")}

    def compute(self, ctx, weights, partition):
        if (weights is None) == (partition is None):
            raise InvalidInput("face_field: connect exactly one of 'weights' and 'partition'")
        values = weights if weights is not None else partition.flexibility
        return np.asarray(values, dtype=np.float64)
