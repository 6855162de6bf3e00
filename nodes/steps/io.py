"""Loading and saving: meshes, animations and markers in and out of a graph (SPEC 4).

Loaders key on their file's content (the engine hashes ``path``
parameters), so editing an input file recomputes exactly what depends on it.
Savers write atomically where the graph says and return the path written.
"""

from __future__ import annotations

import numpy as np

from animsynth.graph import In, Node, Out, Param, register
from animsynth.graph.footprint import Written
from animsynth.nodes import types
from animsynth.nodes.formats import (
    read_animation,
    read_markers,
    read_mesh,
    unwritable_animation,
    unwritable_mesh,
    write_animation,
    write_mesh,
)
from animsynth.nodes.formats.markers import inline_markers
from animsynth.nodes.formats.ply import vertex_average
from animsynth.nodes.formats.sequence import is_sequence_path, sequence_footprint
from animsynth.nodes.kernels.errors import InvalidInput
from animsynth.nodes.kernels.shading import blue_to_red


@register
class LoadMesh(Node):
    """Read a triangle mesh: OBJ (vertex order kept exactly), PLY, OFF, NPZ or USD."""

    type_id = "load_mesh"
    outputs = {"mesh": Out(types.Mesh, doc="the mesh as stored, polygons fan-triangulated")}
    params = {"path": Param("path", doc="mesh file, relative to the graph file")}

    def compute(self, ctx, path):
        return read_mesh(path)


@register
class LoadAnimation(Node):
    """Read an animation: NPZ, .glb, USD, a folder or glob of OBJ/PLY frames, or a PC2/MDD cache."""

    type_id = "load_animation"
    outputs = {"animation": Out(types.Animation, doc="reference mesh and frames"),
               "mesh": Out(types.Mesh, doc="the reference (rest) mesh alone")}
    params = {
        "path": Param("path", doc="NPZ, .glb or USD file, frame folder or glob, or PC2/MDD file"),
        "reference": Param("path", None, doc="rest-pose mesh, for frame folders and PC2"),
        "fps": Param("float", None, range=(1e-3, 1e4), doc="frames per second "
                     "(default: the file's, else 24)"),
    }

    def compute(self, ctx, path, reference, fps):
        animation = read_animation(path, reference=reference, fps=fps)
        return {"animation": animation, "mesh": animation.reference}


@register
class LoadMarkers(Node):
    """Corresponding vertex pairs (source, target), from a text file or inline in the graph."""

    type_id = "load_markers"
    inputs = {"source": In(types.Mesh, optional=True, doc="checks source indices when given"),
              "target": In(types.Mesh, optional=True, doc="checks target indices when given")}
    outputs = {"markers": Out(types.Markers, doc="(p, 2) int pairs, 0-based")}
    params = {
        "path": Param("path", None, doc="text file: 'source_vertex target_vertex' a line"),
        "pairs": Param("list", None, items="int", item_length=2,
                       doc="inline pairs [[source, target], ...] instead of a file"),
    }

    @classmethod
    def params_problem(cls, params):
        if (params["path"] is None) == (params["pairs"] is None):
            return "set exactly one of 'path' (a marker file) and 'pairs' (inline pairs)"
        pairs = params["pairs"]
        if pairs is not None and not pairs:
            return "pairs is empty: give at least one [source_vertex, target_vertex]"
        if pairs is not None and any(v < 0 for pair in pairs for v in pair):
            return "pairs must be [source_vertex, target_vertex] lists of non-negative integers"
        return None

    def compute(self, ctx, source, target, path, pairs):
        n_source = None if source is None else source.n_vertices
        n_target = None if target is None else target.n_vertices
        if (path is None) == (pairs is None):
            raise InvalidInput("set exactly one of 'path' and 'pairs'")
        if path is not None:
            return read_markers(path, n_source, n_target)
        return inline_markers(pairs, n_source, n_target)


@register
class SaveAnimation(Node):
    """Write an animation: .npz, .glb (morph targets), .usd/.usda/.usdc, .pc2, .mdd, or an OBJ sequence."""

    type_id = "save_animation"
    version = 2  # its cache entries list every frame file it wrote
    inputs = {"animation": In(types.Animation)}
    outputs = {"file": Out(types.File, doc="the path written")}
    params = {"path": Param("output_path", doc="file to write; the extension picks the "
                            "format ('frame_####.obj' writes an OBJ per frame)")}

    @classmethod
    def params_problem(cls, params):
        return unwritable_animation(params["path"])

    @classmethod
    def written(cls, name, path):
        if not is_sequence_path(path):
            return super().written(name, path)
        try:
            return Written(*sequence_footprint(path))
        except InvalidInput:
            return super().written(name, path)  # a bad pattern is reported by params_problem

    def compute(self, ctx, animation, path):
        write_animation(path, animation)
        return path


@register
class SaveMesh(Node):
    """Write a mesh (OBJ, PLY, NPZ, USD); with a field, a PLY with blue-to-red face and vertex colors."""

    type_id = "save_mesh"
    version = 2  # a field also colors the vertices
    inputs = {"mesh": In(types.Mesh),
              "field": In(types.FaceField, optional=True, doc="values in [0, 1] to color faces "
                          "and vertices (their area-weighted average over the faces around)")}
    outputs = {"file": Out(types.File, doc="the path written")}
    params = {"path": Param("output_path", doc="file to write: .obj (vertex order kept), .ply "
                            "(needed with a field), .npz, .usd/.usda/.usdc")}

    @classmethod
    def params_problem(cls, params):
        return unwritable_mesh(params["path"])

    def compute(self, ctx, mesh, field, path):
        if field is None:
            write_mesh(path, mesh)
        else:
            at_vertices = vertex_average(mesh.vertices, mesh.faces, np.nan_to_num(field))
            write_mesh(path, mesh, face_colors=blue_to_red(field),
                       vertex_colors=blue_to_red(at_vertices))
        return path
