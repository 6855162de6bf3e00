"""Picture nodes: thin declarations around the kernels of ``pictures``.

Every node writes one file where its ``path`` says and outputs that path.
They share the view parameters (azimuth, elevation, width, height, up,
shading) and report which renderer drew the picture as their last progress
message; the file itself says so too (PNG text "Renderer", GIF comment).
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from animsynth.graph import In, Node, Out, Param, register
from animsynth.nodes import types
from animsynth.nodes.formats.images import write_movie, write_png
from animsynth.nodes.kernels.camera import UP_AXES
from animsynth.nodes.kernels.errors import InvalidInput
from animsynth.nodes.kernels.pictures import (
    View,
    animation_pictures,
    field_picture,
    filmstrip_picture,
    pair_picture,
    partition_picture,
)

log = logging.getLogger("animsynth.render")


def view_params(width: int, height: int) -> dict[str, Param]:
    """The parameters every picture node has, with a default panel size."""
    return {
        "azimuth": Param("float", 45.0, range=(-360.0, 360.0),
                         doc="degrees around the up axis; 0 looks at the front (+Z, or -Y if Z is up)"),
        "elevation": Param("float", 20.0, range=(-90.0, 90.0), doc="degrees above the horizon"),
        "width": Param("int", width, range=(8, 8192), doc="pixels of one panel"),
        "height": Param("int", height, range=(8, 8192), doc="pixels of one panel"),
        "up": Param("str", "y", choices=UP_AXES, doc="the world's up axis"),
        "shading": Param("str", "smooth", choices=("smooth", "flat"),
                         doc="lighting normals: per vertex (smooth) or per face (flat)"),
    }


def make_view(azimuth: float, elevation: float, width: int, height: int, up: str,
              shading: str) -> View:
    """The View that the shared parameters describe."""
    return View(width, height, azimuth, elevation, up, smooth=shading == "smooth")


def report(ctx, renderer: str, path: str) -> None:
    """Say which renderer drew the picture: in the node's progress and in the log."""
    log.info("%s: %s drawn by %s", ctx.node_id, path, renderer)
    ctx.progress(1, 1, f"drawn by {renderer}")


def partition_labels(partition, n_faces: int) -> tuple[np.ndarray, np.ndarray | None]:
    """Part labels per face, and which faces are stiff, from the forms a partition takes.

    Parameters
    ----------
    partition : an (m,) int array of labels (negative = flexible); or an object
        with ``parts`` (m,) (``animsynth.nodes.kernels.partition.Partition``, -1 flexible);
        or one with ``labels`` (m,) and optionally ``stiff``, per face (m,) or per
        label (P,) bool
    n_faces : int, m

    Returns
    -------
    labels : (m,) int array
    stiff : (m,) bool array or None (then negative labels alone mark flexible faces)
    """
    stiff = None
    if hasattr(partition, "parts"):
        labels = partition.parts
    elif hasattr(partition, "labels"):
        labels, stiff = partition.labels, getattr(partition, "stiff", None)
    else:
        labels = partition
    labels = np.asarray(labels)
    if labels.ndim != 1 or not np.issubdtype(labels.dtype, np.integer):
        raise InvalidInput(f"partition: expected (m,) integer labels, got {labels.dtype} "
                           f"array of shape {labels.shape}")
    if stiff is not None:
        stiff = np.asarray(stiff, dtype=bool)
        if stiff.shape != (n_faces,):
            # One flag per label: look each face's label up (flexible labels are negative).
            if labels.max(initial=-1) >= len(stiff):
                raise InvalidInput(f"partition: {len(stiff)} stiff flags for labels up to "
                                   f"{int(labels.max())}")
            stiff = np.where(labels >= 0, stiff[np.maximum(labels, 0)], False)
    return labels, stiff


class Picture(Node):
    """What the picture nodes share: the kind of file they write, and writing it."""

    suffixes: tuple[str, ...] = (".png",)

    @classmethod
    def params_problem(cls, params):
        suffix = Path(params["path"]).suffix.lower()
        if suffix not in cls.suffixes:
            return (f"{cls.type_id} writes {' or '.join(cls.suffixes)} files, not "
                    f"'{suffix or 'no extension'}'")
        return None

    @staticmethod
    def written_png(ctx, rendered, path: str) -> str:
        """Write a one-picture rendering as PNG at ``path``, say which renderer drew it,
        and return the path (the node's output)."""
        write_png(path, rendered.images[0], rendered.renderer)
        report(ctx, rendered.renderer, path)
        return path


@register
class RenderField(Picture):
    """Picture of a per-face field as a blue-to-red heat map (indicator, blending weights)."""

    type_id = "render_field"
    inputs = {"mesh": In(types.Mesh), "field": In(types.FaceField, doc="(m,) values")}
    outputs = {"file": Out(types.File, doc="the PNG written")}
    params = {
        "path": Param("output_path", doc="PNG file to write"),
        "low": Param("float", 0.0, doc="value drawn blue"),
        "high": Param("float", 1.0, doc="value drawn red"),
        **view_params(800, 600),
    }

    def compute(self, ctx, mesh, field, path, low, high, **view):
        return self.written_png(ctx, field_picture(mesh, field, make_view(**view), low, high), path)


@register
class RenderPartition(Picture):
    """Picture of stiff parts in distinct colours, flexible faces grey, the selection vivid."""

    type_id = "render_partition"
    inputs = {"mesh": In(types.Mesh),
              "partition": In(types.Any, doc="Partition, or (m,) int labels (negative flexible)"),
              "selection": In(types.Selection, optional=True,
                              doc="(m,) bool; unselected faces are drawn faded")}
    outputs = {"file": Out(types.File, doc="the PNG written")}
    params = {"path": Param("output_path", doc="PNG file to write"), **view_params(800, 600)}

    def compute(self, ctx, mesh, partition, selection, path, **view):
        labels, stiff = partition_labels(partition, mesh.n_faces)
        rendered = partition_picture(mesh, labels, stiff, selection, make_view(**view))
        return self.written_png(ctx, rendered, path)


@register
class RenderPair(Picture):
    """Picture of two meshes side by side, e.g. the warped source beside the target."""

    type_id = "render_pair"
    inputs = {"left": In(types.Mesh, doc="drawn blue, e.g. the warped source"),
              "right": In(types.Mesh, doc="drawn orange, e.g. the target")}
    outputs = {"file": Out(types.File, doc="the PNG written")}
    params = {
        "path": Param("output_path", doc="PNG file to write"),
        "shared_camera": Param("bool", True, doc="one camera for both (sizes compare) or "
                               "each mesh framed on its own"),
        **view_params(800, 600),
    }

    def compute(self, ctx, left, right, path, shared_camera, **view):
        return self.written_png(ctx, pair_picture(left, right, make_view(**view), shared_camera), path)


@register
class RenderFilmstrip(Picture):
    """Picture of evenly spaced frames of an animation, one camera for all."""

    type_id = "render_filmstrip"
    inputs = {"animation": In(types.Animation)}
    outputs = {"file": Out(types.File, doc="the PNG written")}
    params = {
        "path": Param("output_path", doc="PNG file to write"),
        "frames": Param("int", 8, range=(1, 1000), doc="panels, first to last frame"),
        "columns": Param("int", 0, range=(0, 1000), doc="panels per row; 0: one row"),
        **view_params(320, 320),
    }

    def compute(self, ctx, animation, path, frames, columns, **view):
        return self.written_png(ctx, filmstrip_picture(animation, frames, make_view(**view), columns), path)


@register
class RenderAnimation(Picture):
    """Animated GIF (or MP4, with imageio-ffmpeg) of an animation, one camera for all frames."""

    type_id = "render_animation"
    suffixes = (".gif", ".mp4")
    inputs = {"animation": In(types.Animation)}
    outputs = {"file": Out(types.File, doc="the GIF or MP4 written")}
    params = {
        "path": Param("output_path", doc=".gif or .mp4 file to write"),
        "step": Param("int", 1, range=(1, 1000), doc="draw every step-th frame"),
        "fps": Param("float", None, range=(0.1, 100.0),
                     doc="playback rate (default: the animation's, divided by step)"),
        **view_params(480, 360),
    }

    def compute(self, ctx, animation, path, step, fps, **view):
        ctx.progress(0, 1, f"rendering {-(-animation.n_frames // step)} frames")
        rendered = animation_pictures(animation, make_view(**view), step)
        write_movie(path, rendered.images, fps or animation.fps / step, rendered.renderer)
        report(ctx, rendered.renderer, path)
        return path
