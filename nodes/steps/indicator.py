"""The ``indicator`` node: per-face flexibility of a source animation (3.1, Eq. 1-2)."""

from __future__ import annotations

from animsynth.graph import In, Node, Out, register
from animsynth.nodes import types
from animsynth.nodes.kernels.gradients import whole
from animsynth.nodes.kernels.indicator import flexibility


@register
class Indicator(Node):
    """Marker indication (section 3.1.1): how flexible each face is, 0 stiff to 1 flexible."""

    type_id = "indicator"
    inputs = {"mesh": In(types.Mesh, doc="the animation's reference mesh"),
              "gradients": In(types.Gradients, doc="its deformation gradients")}
    outputs = {"flexibility": Out(types.FaceField, doc="(m,) in [0, 1], Eq. 1 averaged")}

    def compute(self, ctx, mesh, gradients):
        return flexibility(whole(gradients).matrices, mesh.faces)
