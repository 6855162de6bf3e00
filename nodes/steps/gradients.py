"""The ``gradients`` node: per-frame deformation gradients of an animation and their polar parts (Eq. 1)."""

from __future__ import annotations

from animsynth.graph import In, Node, Out, register
from animsynth.nodes import types
from animsynth.nodes.kernels.gradients import PolarGradients, deformation_gradients
from animsynth.nodes.kernels.resources import check_memory


@register
class Gradients(Node):
    """Deformation gradients of every face in every frame, with their polar rotations."""

    type_id = "gradients"
    inputs = {"animation": In(types.Animation, doc="frames over one reference mesh")}
    outputs = {"gradients": Out(types.Gradients, doc="(k, m) D and R of D = R S, decomposed once")}

    def compute(self, ctx, animation):
        k, m = animation.n_frames, animation.reference.n_faces
        # D, R, and the polar decomposition's working copy of D.
        check_memory(k * m * (9 + 4 + 9) * 8, f"gradients of {k} frames x {m} faces")
        matrices = deformation_gradients(animation.reference.vertices, animation.reference.faces,
                                         animation.frames)
        return PolarGradients.from_matrices(matrices)
