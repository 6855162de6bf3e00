"""The ``correspondence`` and ``map_gradients`` nodes: target faces matched to source faces (3.1, Eq. 4)."""

from __future__ import annotations

from animsynth.graph import In, Node, Out, Param, register
from animsynth.nodes import types
from animsynth.nodes.kernels.correspondence import (
    MAX_NEIGHBOURS,
    RADIUS,
    fallback_warning,
    map_polar_gradients,
    match_faces,
)
from animsynth.nodes.kernels.gradients import whole
from animsynth.nodes.kernels.resources import check_memory


@register
class Correspondence(Node):
    """Compatible faces of the warped meshes (3.1.3): close centroids, normals < 90 degrees."""

    type_id = "correspondence"
    # 2: Gaussian weights in distance over face size, narrowing where the meshes agree
    # (was: uniform, or one face when centroids agreed to 1e-9 of the diagonal).
    version = 2
    inputs = {"source": In(types.Mesh, doc="the warped source (warp.source)"),
              "target": In(types.Mesh, doc="the warped target (warp.target)")}
    outputs = {"correspondence": Out(types.Correspondence,
                                     doc="(m_target, m_source) averaging operator, rows sum to 1")}
    params = {
        "radius": Param("float", RADIUS, range=(0.0, 1.0),
                        doc="centroid distance, as a fraction of the bounding-box diagonal"),
        "max_neighbours": Param("int", MAX_NEIGHBOURS, range=(1, 100000),
                                doc="average at most this many nearest compatible faces"),
    }

    def compute(self, ctx, source, target, radius, max_neighbours):
        match = match_faces(source.vertices, source.faces, target.vertices, target.faces,
                            radius, max_neighbours)
        message = fallback_warning(match.fell_back, radius)
        if message:
            ctx.warn(message)
        return match.operator


@register
class MapGradients(Node):
    """A source animation's deformation gradients carried onto the target's faces."""

    type_id = "map_gradients"
    inputs = {"gradients": In(types.Gradients, doc="the source's (gradients node)"),
              "correspondence": In(types.Correspondence)}
    outputs = {"gradients": Out(types.Gradients, doc="(k, m_target), with polar parts")}

    def compute(self, ctx, gradients, correspondence):
        k, m = gradients.n_frames, correspondence.shape[0]
        check_memory(k * m * (9 + 4) * 8, f"mapped gradients of {k} frames x {m} faces")
        return map_polar_gradients(correspondence, whole(gradients))
