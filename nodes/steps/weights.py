"""The blending-weight nodes: Eq. 5 on the partition, and geodesic weights."""

from __future__ import annotations

from animsynth.graph import In, Node, Out, Param, register
from animsynth.nodes import types
from animsynth.nodes.kernels.weights import KAPPA, PartitionBlend, geodesic_weights


@register
class BlendSystem(Node):
    """Eq. 5's system for one partition, factored once and reused by every selection."""

    type_id = "blend_system"
    inputs = {"mesh": In(types.Mesh, doc="the target"), "partition": In(types.Partition)}
    outputs = {"system": Out(types.Solver, memory_only=True, doc="the factored Eq. 5")}
    params = {"kappa": Param("float", KAPPA, range=(1e-6, 1e12), doc="kappa of Eq. 5")}

    def compute(self, ctx, mesh, partition, kappa):
        return PartitionBlend(mesh.faces, partition.parts, kappa)


@register
class BlendWeights(Node):
    """Blending weights (3.2.2, Eq. 5): 1 on selected stiff faces, 0 on other stiff faces."""

    type_id = "blend_weights"
    inputs = {"system": In(types.Solver, doc="from blend_system"),
              "selection": In(types.Selection, doc="from select")}
    outputs = {"weights": Out(types.Weights, doc="(m,) in [0, 1], smooth across flexible faces")}

    def compute(self, ctx, system, selection):
        weights = system.weights(selection)
        if not weights.any():
            ctx.warn("every blending weight is 0: this layer will not change the animation")
        elif (weights == 1).all():
            ctx.warn("every blending weight is 1: this layer replaces the whole base")
        return weights


@register
class GeodesicWeights(Node):
    """Weights falling from 1 to 0 over a distance from a scribble (paper section 4, faces)."""

    type_id = "geodesic_weights"
    inputs = {"mesh": In(types.Mesh), "scribble": In(types.Scribble)}
    outputs = {"weights": Out(types.Weights, doc="(m,) in [0, 1]")}
    params = {
        "distance": Param("float", 0.1, range=(0.0, 10.0),
                          doc="width of the falloff, as a fraction of the bounding-box diagonal"),
        "kappa": Param("float", KAPPA, range=(1e-6, 1e12), doc="kappa of Eq. 5"),
    }

    def compute(self, ctx, mesh, scribble, distance, kappa):
        return geodesic_weights(mesh.vertices, mesh.faces, scribble, distance, kappa)
