"""The ``transform`` node: a mesh scaled, rotated and moved."""

from __future__ import annotations

import numpy as np

from animsynth.graph import In, Node, Out, Param, register
from animsynth.nodes import types
from animsynth.nodes.kernels.mesh import Mesh
from animsynth.nodes.kernels.transform import transformed_vertices


@register
class Transform(Node):
    """Scale, rotate and move a mesh (faces reversed when the scale mirrors it)."""

    type_id = "transform"
    inputs = {"mesh": In(types.Mesh)}
    outputs = {"mesh": Out(types.Mesh)}
    params = {
        "scale": Param("list", [1.0, 1.0, 1.0], items="float", length=3, doc="factors along x, y, z"),
        "axis": Param("list", [0.0, 0.0, 1.0], items="float", length=3, doc="rotation axis [x, y, z]"),
        "angle": Param("float", 0.0, range=(-3600.0, 3600.0), doc="rotation, degrees"),
        "translate": Param("list", [0.0, 0.0, 0.0], items="float", length=3, doc="offset [x, y, z]"),
    }

    def compute(self, ctx, mesh, scale, axis, angle, translate):
        vertices = transformed_vertices(mesh.vertices, scale, axis, np.radians(angle), translate)
        # A mirroring scale turns faces inside out; reversing them keeps normals outward.
        faces = mesh.faces[:, ::-1] if np.prod(scale) < 0 else mesh.faces
        return Mesh(vertices, faces)
