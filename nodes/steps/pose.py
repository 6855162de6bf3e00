"""The ``pose`` node: joint rotations by the user, applied to one frame's gradients."""

from __future__ import annotations

import numpy as np

from animsynth.graph import In, Node, Out, Param, register
from animsynth.nodes import types
from animsynth.nodes.kernels.pose import pose_rotations
from animsynth.nodes.kernels.rotations import (
    matrices_from_quaternions,
    quaternions_from_matrices,
)


@register
class Pose(Node):
    """Pose edit (3.2.4): rotate a part of the target, the flexible faces around it blended."""

    type_id = "pose"
    inputs = {"weights": In(types.Weights, doc="1 on the part to rotate (blend_weights of its "
                            "selection), fractional around it"),
              "rotations": In(types.Rotations, optional=True, doc="earlier pose edits, applied first")}
    outputs = {"rotations": Out(types.Rotations, doc="(m, 4) quaternion per face")}
    params = {
        "axis": Param("list", [0.0, 0.0, 1.0], items="float", length=3, doc="rotation axis [x, y, z]"),
        "angle": Param("float", 0.0, range=(-3600.0, 3600.0), doc="degrees, right-hand rule"),
        "view": Param("list", None, items="float", length=3, item_length=3,
                      doc="3x3 view-to-world rotation: the axis is in view "
                      "coordinates (e.g. the screen's) when given"),
    }

    def compute(self, ctx, weights, rotations, axis, angle, view):
        view_rotation = None if view is None else np.asarray(view, dtype=np.float64)
        edit = pose_rotations(weights, np.asarray(axis, dtype=np.float64), np.radians(angle),
                              view_rotation)
        if rotations is None:
            return edit
        return quaternions_from_matrices(matrices_from_quaternions(edit)
                                         @ matrices_from_quaternions(rotations))
