"""The ``warp`` node: the source mesh brought onto the target by markers (3.1, Eq. 3)."""

from __future__ import annotations

from animsynth.graph import In, Node, Out, Param, register
from animsynth.nodes import types
from animsynth.nodes.kernels.mesh import (
    Mesh,
)
from animsynth.nodes.kernels.warp import MARKER_WEIGHT, check_markers, warp_meshes, warp_warnings


@register
class Warp(Node):
    """Least squares meshes of source and target pinned at the target markers (3.1.2)."""

    type_id = "warp"
    # 2: refine by default, five closing steps at full closeness instead of one.
    version = 2
    inputs = {"source": In(types.Mesh), "target": In(types.Mesh),
              "markers": In(types.Markers, doc="(source vertex, target vertex) pairs")}
    outputs = {"source": Out(types.Mesh, doc="the source warped toward the target's shape"),
               "target": Out(types.Mesh, doc="the target warped the same way")}
    params = {
        "weight": Param("float", MARKER_WEIGHT, range=(1e-6, 1e12),
                        doc="w of Eq. 2, on meshes scaled to a unit diagonal"),
        "refine": Param("bool", True, doc="fit the warped source to the warped target's "
                        "surface (iterated closest points, not in the paper; false: the "
                        "paper's warp alone)"),
    }

    def compute(self, ctx, source, target, markers, weight, refine):
        source_warped, target_warped = warp_meshes(source.vertices, source.faces, target.vertices,
                                                   target.faces, markers, weight, refine)
        for message in warp_warnings(source.vertices, source.faces, target.vertices,
                                     target.faces, check_markers(markers, source.n_vertices,
                                                                 target.n_vertices),
                                     source_warped, target_warped):
            ctx.warn(message)
        return {"source": Mesh(source_warped, source.faces),
                "target": Mesh(target_warped, target.faces)}
