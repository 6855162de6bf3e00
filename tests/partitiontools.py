"""The bent tube's stiff parts, which the partition and blending-weight tests share."""

from __future__ import annotations

from synthetic import bending_tube

from animsynth.nodes.kernels.gradients import deformation_gradients
from animsynth.nodes.kernels.indicator import flexibility
from animsynth.nodes.kernels.partition import stiff_parts


def tube_partition():
    """The bending tube (:func:`synthetic.bending_tube`) and its stiff parts: (tube, (m,) int
    array of part ids, -1 on flexible faces)."""
    tube = bending_tube()
    mesh = tube.animation.reference
    flex = flexibility(deformation_gradients(mesh.vertices, mesh.faces, tube.animation.frames), mesh.faces)
    return tube, stiff_parts(mesh.faces, flex)
