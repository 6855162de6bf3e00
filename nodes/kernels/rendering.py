"""The renderer: every pixel ray cast through open3d's RaycastingScene, shaded in numpy.

A picture is a list of :class:`Panel` (a mesh, its colours and a camera)
rendered to images of one size. For each panel:

1. the rays of the pixels inside the mesh's screen box (the rest is
   background) are cast through a :class:`~animsynth.nodes.kernels.raycast.Scene`
   (Embree; one scene per panel, since open3d cannot move the vertices of
   a scene it has built);
2. every hit is shaded from its face id and barycentric coordinates: the
   colour of the face, or the vertex colours interpolated; the normal
   interpolated from the vertex normals (smooth) or the face's (flat); the
   headlight and per-vertex ambient occlusion of ``shading``;
3. antialiasing where it shows: pixels whose colour differs from a
   neighbour's by more than :data:`EDGE_CONTRAST` (silhouettes, creases,
   colour boundaries) cast four more rays on a rotated grid and take the
   mean of the five. Smooth interiors, most of a picture, cost one ray.

The old numpy z-buffer and the open3d Filament worker are gone: ray casting
is exact at silhouettes, shades per pixel rather than per corner, and draws
the 6,000-face monster in a few milliseconds a frame, where the z-buffer took
0.18 s and Filament on llvmpipe stalled for tens of seconds on some meshes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from animsynth.nodes.kernels.camera import Camera, project, ray_directions
from animsynth.nodes.kernels.mesh import face_normals, vertex_normals
from animsynth.nodes.kernels.raycast import Scene, open3d_module
from animsynth.nodes.kernels.shading import ambient_occlusion, headlight

BACKGROUND = np.array([1.0, 1.0, 1.0], dtype=np.float32)
TILE = 8  # pixels a side of the tiles that decide where rays are cast
# Colour difference to a neighbour (0-1 per channel) past which a pixel is antialiased.
EDGE_CONTRAST = 0.06
# Sub-pixel offsets of the extra rays at edges: a rotated grid, which resolves near-
# horizontal and near-vertical edges into four levels each.
SUBSAMPLES = np.array([[-0.125, -0.375], [0.375, -0.125], [0.125, 0.375], [-0.375, 0.125]])
OCCLUSION_STRENGTH = 0.45  # brightness lost where every ambient ray is blocked


def renderer_name() -> str:
    """What draws the pictures, as the files record it."""
    return f"open3d {open3d_module().__version__} RaycastingScene (Embree, CPU)"


@dataclass(frozen=True)
class Panel:
    """One mesh seen by one camera.

    Attributes
    ----------
    positions : (n, 3) float array
    faces : (m, 3) int array
    camera : Camera
    face_colors : (m, 3) or (3,) float array in [0, 1], RGB; or None with vertex_colors
    vertex_colors : (n, 3) float array in [0, 1], interpolated over faces; or None
    smooth : bool, normals interpolated from the vertices (True) or per face
    occlusion : bool, darken creases by ambient occlusion
    """

    positions: np.ndarray
    faces: np.ndarray
    camera: Camera
    face_colors: np.ndarray | None = None
    vertex_colors: np.ndarray | None = None
    smooth: bool = True
    occlusion: bool = True


@dataclass(frozen=True)
class Rendered:
    """Images and the renderer that made them.

    Attributes
    ----------
    images : list of (height, width, 3) uint8 arrays
    renderer : str, e.g. "open3d 0.20.0 RaycastingScene (Embree, CPU)"
    """

    images: list
    renderer: str


def render_panels(panels: list[Panel]) -> Rendered:
    """Render panels by ray casting.

    Parameters
    ----------
    panels : list of Panel, all of one picture size

    Returns
    -------
    Rendered, one image per panel
    """
    if len({(p.camera.width, p.camera.height) for p in panels}) != 1:
        raise ValueError("all panels of one render must have the same size")
    return Rendered([render_panel(panel) for panel in panels], renderer_name())


def pixel_rays(camera: Camera, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Unit directions of the rays from the eye through picture positions.

    Parameters
    ----------
    camera : Camera
    x, y : (p,) float arrays, picture positions in pixels (centres at half-integers,
        y downwards, as :func:`camera.project`)

    Returns
    -------
    (p, 3) float32 array
    """
    # float32: what Embree takes.
    return ray_directions(camera, np.stack([x, y], axis=-1)).astype(np.float32)


def covered_pixels(camera: Camera, positions: np.ndarray, faces: np.ndarray,
                   tile: int = TILE) -> np.ndarray:
    """Flat indices of the pixels that faces may cover: the tiles their boxes touch.

    Rays elsewhere would all miss; on a picture that frames a whole animation
    a frame's mesh covers a third of it or less. Each face's screen box, one
    pixel larger (for the sub-pixel rays at edges), is cut into
    ``tile``-pixel tiles by expanding the boxes with ``np.repeat``.

    Parameters
    ----------
    camera : Camera
    positions : (n, 3) float array
    faces : (m, 3) int array, in front of the camera
    tile : int, tile size in pixels

    Returns
    -------
    (p,) int64 array of y * width + x, each pixel once, tile by tile
    """
    width, height = camera.width, camera.height
    pixels, depth = project(camera, positions)
    corners = pixels[faces]
    in_front = np.all(depth[faces] > 0, axis=1)
    corners = corners[in_front]
    columns, rows = -(-width // tile), -(-height // tile)
    low = np.floor((corners.min(axis=1) - 1) / tile).astype(np.int64)
    high = np.floor((corners.max(axis=1) + 1) / tile).astype(np.int64)
    low = np.maximum(low, 0)
    high = np.minimum(high, [columns - 1, rows - 1])
    size = high - low + 1
    keep = np.all(size > 0, axis=1)
    low, size = low[keep], size[keep]
    counts = size[:, 0] * size[:, 1]
    owner = np.repeat(np.arange(len(counts)), counts)
    local = np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts)
    tx = low[owner, 0] + local % size[owner, 0]
    ty = low[owner, 1] + local // size[owner, 0]
    marked = np.zeros(rows * columns, dtype=bool)
    marked[ty * columns + tx] = True
    ty, tx = np.divmod(np.flatnonzero(marked), columns)
    offsets = np.arange(tile)
    x = (tx[:, None, None] * tile + offsets[None, None, :])  # (t, 1, tile)
    y = (ty[:, None, None] * tile + offsets[None, :, None])  # (t, tile, 1)
    x, y = np.broadcast_arrays(x, y)
    inside = (x < width) & (y < height)
    return (y * width + x)[inside]


class Surface:
    """What shading a panel's hits needs, computed once per panel (float32: 8-bit output).

    Parameters
    ----------
    panel : Panel
    scene : Scene of its mesh
    """

    def __init__(self, panel: Panel, scene: Scene) -> None:
        self.panel = panel
        self.scene = scene
        positions, faces = np.asarray(panel.positions, np.float64), np.asarray(panel.faces)
        self.faces = faces
        normals = vertex_normals(positions, faces)
        self.vertex_normals = normals.astype(np.float32)
        self.face_normals = face_normals(positions, faces).astype(np.float32)
        if panel.occlusion:
            seen = ambient_occlusion(scene, positions, normals)
            self.vertex_light = (1 - OCCLUSION_STRENGTH * (1 - seen)).astype(np.float32)
        else:
            self.vertex_light = None
        if panel.vertex_colors is None:
            self.face_colors = np.broadcast_to(np.asarray(panel.face_colors, np.float32),
                                               (len(faces), 3))
            self.vertex_colors = None
        else:
            self.vertex_colors = np.asarray(panel.vertex_colors, np.float32)

    def shade(self, directions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Colour seen along rays from the eye.

        Parameters
        ----------
        directions : (p, 3) float32 array, unit

        Returns
        -------
        colour : (p, 3) float32 array in [0, 1], BACKGROUND where a ray misses
        hit : (p,) bool array
        """
        hits = self.scene.cast(self.panel.camera.eye, directions, unit=True)
        colour = np.empty(directions.shape, dtype=np.float32)
        colour[:] = BACKGROUND
        hit = hits.hit
        face, uv = hits.face[hit], hits.uv[hit]
        corners = self.faces[face]  # (h, 3)
        weights = np.empty((len(face), 3), dtype=np.float32)
        weights[:, 1:] = uv
        weights[:, 0] = 1 - uv[:, 0] - uv[:, 1]

        def interpolate(values: np.ndarray) -> np.ndarray:
            # Barycentric mix of per-vertex values (n, ...) at the hits, corner by corner.
            w = weights.reshape(len(face), 3, *([1] * (values.ndim - 1)))
            return (w[:, 0] * values[corners[:, 0]] + w[:, 1] * values[corners[:, 1]]
                    + w[:, 2] * values[corners[:, 2]])

        normals = interpolate(self.vertex_normals) if self.panel.smooth else self.face_normals[face]
        light = headlight(normals, directions[hit])
        if self.vertex_light is not None:
            light *= interpolate(self.vertex_light)
        base = self.face_colors[face] if self.vertex_colors is None else interpolate(
            self.vertex_colors)
        colour[hit] = np.minimum(base * light[:, None], 1.0)
        return colour, hit


def render_panel(panel: Panel) -> np.ndarray:
    """Picture of one panel on a white background.

    Parameters
    ----------
    panel : Panel

    Returns
    -------
    (camera.height, camera.width, 3) uint8 array
    """
    camera = panel.camera
    width, height = camera.width, camera.height
    image = np.empty((height * width, 3), dtype=np.float32)
    image[:] = BACKGROUND
    faces = np.asarray(panel.faces)
    positions = np.asarray(panel.positions, np.float64)
    pixels = covered_pixels(camera, positions, faces) if len(faces) else np.zeros(0, np.int64)
    if len(pixels) == 0:
        return _to_bytes(image.reshape(height, width, 3))
    surface = Surface(panel, Scene(positions, faces))
    ys, xs = np.divmod(pixels, width)
    image[pixels], _ = surface.shade(pixel_rays(camera, xs + 0.5, ys + 0.5))
    image = image.reshape(height, width, 3)
    # Antialias only inside the covered rows and columns: elsewhere all is background.
    x0, x1, y0, y1 = xs.min(), xs.max() + 1, ys.min(), ys.max() + 1
    box = image[y0:y1, x0:x1]
    rows, columns = np.nonzero(edge_pixels(box))
    if len(rows):
        x = (np.add.outer(columns + x0 + 0.5, SUBSAMPLES[:, 0])).ravel()
        y = (np.add.outer(rows + y0 + 0.5, SUBSAMPLES[:, 1])).ravel()
        extra, _ = surface.shade(pixel_rays(camera, x, y))
        samples = extra.reshape(len(rows), len(SUBSAMPLES), 3).sum(axis=1)
        box[rows, columns] = (box[rows, columns] + samples) / (len(SUBSAMPLES) + 1)
    return _to_bytes(image)


def edge_pixels(colour: np.ndarray) -> np.ndarray:
    """Pixels whose colour differs from a 4-neighbour's by more than EDGE_CONTRAST.

    Parameters
    ----------
    colour : (h, w, 3) float array

    Returns
    -------
    (h, w) bool array; both pixels of a contrasting pair are marked
    """
    edge = np.zeros(colour.shape[:2], dtype=bool)
    across, down = (np.abs(np.diff(colour, axis=axis)) > EDGE_CONTRAST for axis in (1, 0))
    across, down = (d[..., 0] | d[..., 1] | d[..., 2] for d in (across, down))
    edge[:, 1:] |= across
    edge[:, :-1] |= across
    edge[1:] |= down
    edge[:-1] |= down
    return edge


def _to_bytes(image: np.ndarray) -> np.ndarray:
    return np.round(np.clip(image, 0.0, 1.0) * 255).astype(np.uint8)
