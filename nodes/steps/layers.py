"""The ``blend`` and ``compound`` nodes: per-face gradients laid over a base (3.2.2, section 4).

The kernels (SLERP of rotations, lerp of stretches, time and looping of
layers) are in :mod:`animsynth.nodes.kernels.layering`.
"""

from __future__ import annotations

import numpy as np

from animsynth.graph import In, Node, Out, Param, register
from animsynth.nodes import types
from animsynth.nodes.kernels.errors import InvalidInput
from animsynth.nodes.kernels.gradients import whole
from animsynth.nodes.kernels.layering import FADE, MAX_OUTPUT_FRAMES, WRAPS, apply_layer, layer_length
from animsynth.nodes.kernels.resources import check_memory


class LayerNode(Node):
    """Shared declaration of the two ways to lay a layer over a base.

    Version 2: a looping layer keeps looping for the whole output, also when
    a later layer makes the output longer; a layer that starts after frame 0
    eases in over ``fade`` frames; an unknown mode is an error.
    """

    version = 2
    mode = ""
    inputs = {"base": In(types.Gradients, optional=True,
                         doc="gradients laid so far (the rest pose when absent)"),
              "layer": In(types.Gradients, doc="a source mapped to the target (map_gradients)"),
              "weights": In(types.Weights, optional=True,
                            doc="where the layer applies (everywhere when absent)")}
    outputs = {"gradients": Out(types.Gradients)}
    params = {
        "start": Param("int", 0, range=(0, 100000), doc="output frame where the layer begins"),
        "speed": Param("float", 1.0, range=(1e-3, 1000.0), doc="layer frames per output frame"),
        "wrap": Param("str", "clamp", choices=WRAPS,
                      doc="after its last frame: hold it (clamp) or start over (loop), to "
                          "the end of the output"),
        "frames": Param("int", 0, range=(0, 100000),
                        doc="output frames; 0 for as many as the base or the layer needs "
                            "(a looping layer fills the length the others give)"),
        "fade": Param("int", FADE, range=(0, 100000),
                      doc="output frames over which the layer eases in after its start, so "
                          "that it does not pop in (none for a layer starting at frame 0)"),
    }

    def compute(self, ctx, base, layer, weights, start, speed, wrap, frames, fade):
        n_output = frames or max(0 if base is None else base.n_frames,
                                 layer_length(layer.n_frames, start, speed, wrap, fade))
        if n_output > MAX_OUTPUT_FRAMES:
            raise InvalidInput(f"the layer's start {start}, speed {speed:g} and fade {fade} over "
                               f"{layer.n_frames} frames ask for {n_output} output frames, more "
                               f"than the limit of {MAX_OUTPUT_FRAMES}: start it earlier or "
                               "play it faster")
        # The output's matrices and quaternions, and as much again for the interpolation's
        # temporaries.
        check_memory(2 * n_output * layer.n_faces * (9 + 4) * 8, f"the {self.mode} of "
                     f"{n_output} frames x {layer.n_faces} faces")
        if weights is None:
            weights = np.ones(layer.n_faces)
        # A layer over the rest pose stores its moved faces alone; laid over, it is made
        # whole for this node's run, not kept in the cache beside its compact form.
        base, layer = None if base is None else whole(base), whole(layer)
        return apply_layer(base, layer, weights, self.mode, start, speed, wrap, frames, fade,
                           warn=ctx.warn)


@register
class Blend(LayerNode):
    """Blend a layer over a base by weight (3.2.2): SLERP rotations, lerp stretches."""

    type_id = "blend"
    mode = "blend"


@register
class Compound(LayerNode):
    """Compound a layer onto a base (3.2.2, Fig. 5, 10): D_base times the layer's weighted D."""

    type_id = "compound"
    mode = "compound"
