"""The ``transfer_system`` and ``transfer`` nodes: target frames from gradients (Eq. 6)."""

from __future__ import annotations

import numpy as np

from animsynth.graph import In, Node, Out, Param, register
from animsynth.nodes import types
from animsynth.nodes.kernels.errors import InvalidInput
from animsynth.nodes.kernels.gradients import MovedGradients
from animsynth.nodes.kernels.mesh import Animation, Mesh
from animsynth.nodes.kernels.pose import posed_gradients, posed_moved_faces, turned_faces
from animsynth.nodes.kernels.transfer import FRAMES_PER_BATCH, DeformationTransfer, frame_solver


@register
class TransferSystem(Node):
    """Eq. 6's system for one target mesh and anchor set, factored once for every frame."""

    type_id = "transfer_system"
    inputs = {"mesh": In(types.Mesh, doc="the target's reference pose")}
    outputs = {"system": Out(types.Solver, memory_only=True, doc="the factored Eq. 6")}
    params = {"anchors": Param("list", [], items="int", doc="vertices fixed at their rest "
                               "position; default one per connected component, at its centre")}

    def compute(self, ctx, mesh, anchors):
        return DeformationTransfer(mesh.vertices, mesh.faces, anchors or None)


@register
class Transfer(Node):
    """Deformation transfer (3.2.3, Eq. 6): the target animation from synthesized gradients.

    Optional inputs add two things to the paper's solve (see the module
    docstring): ``base`` with the layers' ``weights`` keeps the faces no layer
    touches at the base animation's positions (compounding, Fig. 5), and
    ``root_motion`` with ``source`` moves the anchors with the source's
    corresponding faces instead of fixing them (section 5's limitation).
    """

    type_id = "transfer"
    inputs = {"system": In(types.Solver, doc="from transfer_system"),
              "gradients": In(types.Gradients, doc="synthesized target gradients M"),
              "rotations": In(types.Rotations, optional=True, doc="pose edits R (pose node)"),
              "base": In(types.Animation, optional=True,
                         doc="the animation the layers were laid over, e.g. the transfer of "
                             "the base gradients alone; needs 'weights'"),
              "weights": In(types.Weights, optional=True, many=True,
                            doc="every layer's blending weights: faces at 0 in all of them keep "
                                "the base's vertex positions (the rest pose without a base)"),
              "source": In(types.Animation, optional=True,
                           doc="the animation being transferred, for root_motion"),
              "correspondence": In(types.Correspondence, optional=True,
                                   doc="target -> source faces, for root_motion; default the "
                                       "identity (a source with the target's faces)")}
    outputs = {"animation": Out(types.Animation)}
    params = {"fps": Param("float", 24.0, range=(1e-3, 1e4), doc="frames per second"),
              "frames": Param("list", None, items="int", doc="solve only these frames (e.g. "
                              "the one on screen during a pose edit); default all"),
              "root_motion": Param("bool", False, doc="move the anchors as the source's "
                                   "corresponding faces move (scaled to the target) instead "
                                   "of fixing them at rest; needs 'source'")}

    def compute(self, ctx, system, gradients, rotations, base, weights, source, correspondence,
                fps, frames, root_motion):
        chosen = np.arange(gradients.n_frames) if frames is None else np.asarray(frames, int)
        if chosen.size == 0 or chosen.min() < 0 or chosen.max() >= gradients.n_frames:
            raise InvalidInput(f"frames {frames} are not among the {gradients.n_frames} frames "
                               "of the gradients")
        solve = frame_solver(system, gradients.n_frames, base, weights, source, correspondence,
                             root_motion, ctx.warn)
        every_frame = frames is None
        turned = None if rotations is None else turned_faces(rotations)
        moved = gradients.moved if rotations is None else posed_moved_faces(
            gradients.moved, turned, len(rotations))
        # A layer over the rest pose stores its moved faces alone: solved from them, or
        # made whole a batch at a time for a pose.
        only_moved = isinstance(gradients, MovedGradients)
        stored = gradients.moved_matrices if only_moved else gradients.matrices
        solved = []
        for first in range(0, len(chosen), FRAMES_PER_BATCH):
            ids = chosen[first:first + FRAMES_PER_BATCH]
            # A run of all frames is sliced, not indexed: a view, where a copy
            # of the batch would cost as much memory traffic as solving it.
            batch = stored[first:first + FRAMES_PER_BATCH] if every_frame else stored[ids]
            if rotations is not None:
                if only_moved:
                    batch = MovedGradients(batch, gradients.moved, gradients.n_faces).matrices
                # A taken or whole-made batch is the node's own copy.
                batch = posed_gradients(batch, rotations, only_moved or not every_frame, turned)
                solved.append(solve(batch, ids, moved))
            else:
                solved.append(solve(batch, ids, moved, only_moved))
            ctx.progress(first + len(batch), len(chosen), "frames solved")
        return Animation(Mesh(system.reference, system.faces), np.concatenate(solved), fps)
