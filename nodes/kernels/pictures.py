"""The pictures: heat maps, partitions, pairs, filmstrips and animations.

Each kernel turns meshes and per-face data into :class:`Panel` objects,
renders them (see ``backend``) and, for several panels, tiles them into one
image; the writers store images as PNG, GIF or MP4, atomically, with the
renderer that made them in the file's metadata. Nothing here imports the
engine.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from animsynth.nodes.kernels.camera import UP_AXES, Camera, frame_points
from animsynth.nodes.kernels.errors import InvalidInput
from animsynth.nodes.kernels.legend import BAR_STRIP, LEGEND_STRIP, caption, colour_bar, decorated, legend
from animsynth.nodes.kernels.mesh import Animation, Mesh, check_mesh
from animsynth.nodes.kernels.rendering import Panel, Rendered, render_panels
from animsynth.nodes.kernels.shading import CLAY, FLEXIBLE_GREY, PAIR_COLORS, blue_to_red, partition_colors

GAP = 6  # pixels between tiled panels
GAP_COLOR = 228  # light grey: panels stay countable without drawing attention
PAIR_LABELS = ("source (warped)", "target")


@dataclass(frozen=True)
class View:
    """How to look at what is rendered.

    Attributes
    ----------
    width, height : int, pixels of one panel
    azimuth, elevation : float, degrees (see ``camera.view_direction``); the
        default is a three-quarter view from the front right, a little above
    up : "y" or "z", the world's up axis
    smooth : bool, smooth (vertex normal) or flat (face normal) shading
    """

    width: int = 800
    height: int = 600
    azimuth: float = 45.0
    elevation: float = 20.0
    up: str = "y"
    smooth: bool = True

    def __post_init__(self) -> None:
        if self.width < 8 or self.height < 8:
            raise InvalidInput(f"picture size {self.width}x{self.height} is too small (min 8x8)")
        if self.up not in UP_AXES:
            raise InvalidInput(f"up axis {self.up!r} is not one of {list(UP_AXES)}")

    def camera(self, points: np.ndarray) -> Camera:
        """A camera of this view framing ``points`` (..., 3)."""
        return frame_points(points, self.width, self.height, self.azimuth, self.elevation, self.up)


def mesh_panel(
    positions: np.ndarray, faces: np.ndarray, face_colors: np.ndarray, camera: Camera,
    smooth: bool,
) -> Panel:
    """A panel of a mesh with flat face colours, lit by the camera's headlight.

    Parameters
    ----------
    positions : (n, 3) float array
    faces : (m, 3) int array
    face_colors : (m, 3) or (3,) float array in [0, 1]
    camera : Camera
    smooth : bool, shading normals (the colours stay per face)

    Returns
    -------
    Panel
    """
    return Panel(positions, faces, camera, face_colors=face_colors, smooth=smooth)


def field_picture(
    mesh: Mesh, field: np.ndarray, view: View = View(), low: float = 0.0, high: float = 1.0,
) -> Rendered:
    """Heat map of a per-face field, blue at ``low`` to red at ``high`` (the paper's Fig. 3).

    Parameters
    ----------
    mesh : Mesh with m faces
    field : (m,) float array, e.g. the indicator's flexibility or blending weights
    view : View
    low, high : float, the values drawn blue and red; values beyond are clipped

    Returns
    -------
    Rendered, one image (view.height, view.width, 3); from DECORATED up, the
    mesh in a narrower panel and a colour bar on the right.
    """
    check_mesh(mesh.vertices, mesh.faces)
    field = np.asarray(field, dtype=np.float64)
    if field.shape != (mesh.n_faces,):
        raise InvalidInput(f"field has shape {field.shape}, expected ({mesh.n_faces},): "
                           "one value per face of the mesh")
    if not np.isfinite(field).all():
        raise InvalidInput(f"field has {int((~np.isfinite(field)).sum())} NaN or Inf values")
    if not high > low:
        raise InvalidInput(f"colour range [{low}, {high}] is empty: 'high' must exceed 'low'")
    colors = blue_to_red((field - low) / (high - low))
    if not decorated(view.width, view.height):
        camera = view.camera(mesh.vertices)
        return render_panels([mesh_panel(mesh.vertices, mesh.faces, colors, camera, view.smooth)])
    narrow = replace(view, width=view.width - BAR_STRIP)
    rendered = render_panels([mesh_panel(mesh.vertices, mesh.faces, colors,
                                         narrow.camera(mesh.vertices), view.smooth)])
    bar = colour_bar(view.height, low, high, blue_to_red)
    return Rendered([np.concatenate([rendered.images[0], bar], axis=1)], rendered.renderer)


def partition_picture(
    mesh: Mesh, labels: np.ndarray, stiff: np.ndarray | None = None,
    selected: np.ndarray | None = None, view: View = View(),
) -> Rendered:
    """Stiff parts in distinct colours, flexible faces grey, the selection highlighted.

    Parameters
    ----------
    mesh : Mesh with m faces
    labels : (m,) int array, part per face, negative for flexible faces
    stiff : (m,) bool array or None, see ``shading.partition_colors``
    selected : (m,) bool array or None; unselected faces are drawn faded
    view : View

    Returns
    -------
    Rendered, one image (view.height, view.width, 3); from DECORATED up, the
    mesh in a narrower panel and a legend of the parts on the right.
    """
    check_mesh(mesh.vertices, mesh.faces)
    for name, values in (("labels", labels), ("stiff", stiff), ("selection", selected)):
        if values is not None and np.shape(values) != (mesh.n_faces,):
            raise InvalidInput(f"partition {name} have shape {np.shape(values)}, expected "
                               f"({mesh.n_faces},): one per face of the mesh")
    colors = partition_colors(labels, stiff, selected)
    if not decorated(view.width, view.height):
        camera = view.camera(mesh.vertices)
        return render_panels([mesh_panel(mesh.vertices, mesh.faces, colors, camera, view.smooth)])
    narrow = replace(view, width=view.width - LEGEND_STRIP)
    rendered = render_panels([mesh_panel(mesh.vertices, mesh.faces, colors,
                                         narrow.camera(mesh.vertices), view.smooth)])
    entries = partition_entries(np.asarray(labels), colors, stiff, selected)
    strip = legend(view.height, entries)
    return Rendered([np.concatenate([rendered.images[0], strip], axis=1)], rendered.renderer)


def partition_entries(labels: np.ndarray, colors: np.ndarray, stiff: np.ndarray | None,
                      selected: np.ndarray | None) -> list[tuple[np.ndarray, str]]:
    """Legend lines of a partition picture: stiff parts, largest first, then flexible faces.

    Parameters
    ----------
    labels : (m,) int array, part per face, negative for flexible faces
    colors : (m, 3) float array, each face's colour as drawn (``partition_colors``)
    stiff, selected : (m,) bool arrays or None, as for :func:`partition_picture`

    Returns
    -------
    list of (rgb (3,), text); a part most of whose faces are selected is marked "*".
    """
    flexible = labels < 0 if stiff is None else (labels < 0) | ~np.asarray(stiff, dtype=bool)
    parts, first, counts = np.unique(labels[~flexible], return_index=True, return_counts=True)
    faces = np.flatnonzero(~flexible)[first]
    chosen = (np.zeros(len(labels), bool) if selected is None
              else np.asarray(selected, dtype=bool))
    share = np.bincount(np.searchsorted(parts, labels[~flexible]), weights=chosen[~flexible],
                        minlength=len(parts)) / np.maximum(counts, 1)
    entries = [(colors[f], f"part {p}: {c} faces" + (" *" if s > 0.5 else ""))
               for p, f, c, s in sorted(zip(parts, faces, counts, share), key=lambda e: -e[2])]
    if flexible.any():
        entries.append((FLEXIBLE_GREY, f"flexible: {int(flexible.sum())}"))
    if selected is not None:
        entries.append((np.ones(3), "* selected"))
    return entries


def pair_picture(left: Mesh, right: Mesh, view: View = View(), shared_camera: bool = True,
                 labels: tuple[str, str] = PAIR_LABELS) -> Rendered:
    """Two meshes side by side, e.g. the warped source and the target (the paper's Fig. 2).

    Parameters
    ----------
    left, right : Mesh
    view : View, of each half
    shared_camera : bool; True frames both meshes with one camera so that their
        sizes and positions compare, False frames each mesh on its own

    labels : two str, captions of the halves (drawn from DECORATED up)

    Returns
    -------
    Rendered, one image (view.height, 2 view.width + GAP, 3)
    """
    meshes = (left, right)
    for name, mesh in zip(("left", "right"), meshes):
        check_mesh(mesh.vertices, mesh.faces, name)
    if shared_camera:
        both = view.camera(np.concatenate([left.vertices, right.vertices]))
        cameras = (both, both)
    else:
        cameras = tuple(view.camera(mesh.vertices) for mesh in meshes)
    panels = [mesh_panel(mesh.vertices, mesh.faces, color, camera, view.smooth)
              for mesh, color, camera in zip(meshes, PAIR_COLORS, cameras)]
    rendered = render_panels(panels)
    images = rendered.images
    if decorated(view.width, view.height):
        images = [caption(image, text) for image, text in zip(images, labels)]
    return Rendered([tile(images, columns=2)], rendered.renderer)


def frame_indices(n_frames: int, count: int) -> np.ndarray:
    """``count`` evenly spaced frame indices from first to last, at most ``n_frames``.

    Returns
    -------
    (min(count, n_frames),) int64 array, increasing, first 0 and last n_frames - 1.
    """
    if count < 1:
        raise InvalidInput(f"frame count {count} must be at least 1")
    return np.round(np.linspace(0, n_frames - 1, min(count, n_frames))).astype(np.int64)


def animation_panels(animation: Animation, indices: np.ndarray, view: View) -> list[Panel]:
    """Panels of some frames, all seen by one camera framing the whole animation.

    Parameters
    ----------
    animation : Animation with k frames
    indices : (p,) int array of frames, each in [0, k)
    view : View

    Returns
    -------
    list of p Panel
    """
    faces = animation.reference.faces
    check_mesh(animation.reference.vertices, faces, "animation reference")
    if not np.isfinite(animation.frames).all():
        raise InvalidInput("animation frames contain NaN or Inf")
    camera = view.camera(animation.frames)
    return [mesh_panel(animation.frames[i], faces, CLAY, camera, view.smooth) for i in indices]


def filmstrip_picture(animation: Animation, count: int = 8, view: View = View(),
                      columns: int = 0) -> Rendered:
    """``count`` evenly spaced frames of an animation in one image, each labelled.

    Parameters
    ----------
    animation : Animation
    count : int, panels (at most the animation's frame count)
    view : View, of each panel
    columns : int, panels per row; 0 puts them all in one row

    Returns
    -------
    Rendered, one image of rows x columns panels
    """
    indices = frame_indices(animation.n_frames, count)
    rendered = render_panels(animation_panels(animation, indices, view))
    labelled = [caption(image, f"frame {i}") for image, i in zip(rendered.images, indices)]
    return Rendered([tile(labelled, columns or len(labelled))], rendered.renderer)


def animation_pictures(animation: Animation, view: View = View(640, 480), step: int = 1,
                       ) -> Rendered:
    """Every ``step``-th frame of an animation, one camera for all.

    Returns
    -------
    Rendered, ceil(k / step) images (view.height, view.width, 3)
    """
    if step < 1:
        raise InvalidInput(f"step {step} must be at least 1")
    indices = np.arange(0, animation.n_frames, step)
    return render_panels(animation_panels(animation, indices, view))


def tile(images: list[np.ndarray], columns: int) -> np.ndarray:
    """Images of one size in a grid, row by row, separated by GAP pixels of light grey.

    Parameters
    ----------
    images : list of p (h, w, 3) uint8 arrays
    columns : int >= 1

    Returns
    -------
    (rows h + (rows - 1) GAP, columns w + (columns - 1) GAP, 3) uint8 array,
    rows = ceil(p / columns); cells past the last image are white.
    """
    h, w, _ = images[0].shape
    rows = -(-len(images) // columns)
    grid = np.full((rows * (h + GAP) - GAP, columns * (w + GAP) - GAP, 3), GAP_COLOR, np.uint8)
    for cell in range(rows * columns):
        r, c = divmod(cell, columns)
        block = grid[r * (h + GAP):r * (h + GAP) + h, c * (w + GAP):c * (w + GAP) + w]
        block[:] = images[cell] if cell < len(images) else 255
    return grid
