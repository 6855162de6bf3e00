"""The ``scribble`` and ``select`` nodes: a user's marks on the target, the stiff parts they pick (3.2.2)."""

from __future__ import annotations

import numpy as np

from animsynth.graph import In, Node, Out, Param, register
from animsynth.nodes import types
from animsynth.nodes.kernels.scribble import (
    is_number,
    parse_spheres,
    parse_strokes,
    scribble_mask,
    selected_faces,
    selection_warning,
)


@register
class Scribble(Node):
    """A raw selection of target faces: ids, vertices, spheres and brush strokes, united."""

    type_id = "scribble"
    inputs = {"mesh": In(types.Mesh, doc="the mesh scribbled on")}
    outputs = {"scribble": Out(types.Scribble, doc="(m,) bool, the marked faces")}
    params = {
        "faces": Param("list", [], items="int", doc="face ids"),
        "vertices": Param("list", [], items="int", doc="vertex ids; faces using one are marked"),
        "spheres": Param("list", [], items="float", item_length=4,
                         doc="[[x, y, z, radius], ...] in mesh units; faces whose "
                         "centroid is inside are marked"),
        "strokes": Param("list", [], doc='[{"points": [[x, y, z], ...], "radius": r}, ...]: '
                         "brush strokes in mesh units"),
        "all": Param("bool", False, doc="mark every face"),
    }

    @classmethod
    def params_problem(cls, params):
        if any(sphere[3] < 0 for sphere in params["spheres"]):
            return "spheres: a radius is negative"
        for i, stroke in enumerate(params["strokes"]):
            if not (isinstance(stroke, dict) and set(stroke) == {"points", "radius"}
                    and isinstance(stroke["points"], list) and stroke["points"]
                    and all(isinstance(p, list) and len(p) == 3
                            and all(is_number(v) for v in p) for p in stroke["points"])
                    and is_number(stroke["radius"]) and stroke["radius"] >= 0):
                return (f'strokes[{i}]: expected {{"points": [[x, y, z], ...], "radius": r}} '
                        "with numbers and a radius >= 0")
        return None

    def compute(self, ctx, mesh, faces, vertices, spheres, strokes, all):
        if all:
            return np.ones(mesh.n_faces, dtype=bool)
        return scribble_mask(mesh.vertices, mesh.faces, faces, vertices, parse_spheres(spheres),
                             parse_strokes(strokes))


@register
class Select(Node):
    """Intelligent scribbling (3.2.1): a stiff part is selected when most of it is scribbled."""

    type_id = "select"
    inputs = {"partition": In(types.Partition), "scribble": In(types.Scribble)}
    outputs = {"selection": Out(types.Selection, doc="(m,) bool, whole stiff parts")}

    def compute(self, ctx, partition, scribble):
        selected = selected_faces(partition.parts, scribble)
        message = selection_warning(partition.parts, np.asarray(scribble, dtype=bool), selected)
        if message:
            ctx.warn(message)
        return selected
