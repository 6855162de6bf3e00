"""The renderer: every pixel ray cast through open3d's RaycastingScene, shaded in numpy.

A picture is a list of :class:`Panel` (a mesh, its colours and a camera)
rendered to images of one size. For each panel:

1. the rays of the pixels in the screen tiles the mesh's faces touch (the
   rest is background) are cast through a
   :class:`~animsynth.nodes.kernels.raycast.Scene` (Embree; one scene per
   panel, since open3d cannot move the vertices of a scene it has built);
2. every hit is shaded from its face id and barycentric coordinates: the
   colour of the face, or the vertex colours interpolated; the normal
   interpolated from the vertex normals (smooth) or the face's (flat); the
   headlight and per-vertex ambient occlusion of ``shading``, computed only
   for the vertices of faces some ray hits (about half of them: the rest
   face away or are hidden);
3. antialiasing where it shows: pixels whose colour differs from a
   neighbour's by more than :data:`EDGE_CONTRAST` (silhouettes, creases,
   colour boundaries) cast four more rays on a rotated grid and take the
   mean of the five. Smooth interiors, most of a picture, cost one ray.

A movie's frames (:data:`FORK_PANELS` panels or more) are drawn in
parallel, one forked process a core
(:func:`~animsynth.nodes.kernels.parallel.forked_map`): open3d casts on one
thread and holds Python's GIL while it does. Each panel is drawn alone, its
scene built on one thread, so that every process draws it to the same
bytes. Panels that share a camera share its rays through the pixel centres.

Per-pixel arrays are kept channel by channel, (3, p) rather than (p, 3): numpy
is several times slower on rows of three than on long rows, and a picture
shades tens of thousands of pixels.

The old numpy z-buffer and the open3d Filament worker are gone: ray casting
is exact at silhouettes and shades per pixel rather than per corner. A
480x360 frame of the 6,000-face monster costs about 26 ms of one core (16 ms
of it in Embree: building the scene, 37,000 rays through the pixels, 26,000
at edges, 12,000 for ambient occlusion), where the z-buffer took 0.18 s and
Filament on llvmpipe stalled for tens of seconds on some meshes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from animsynth.nodes.kernels.camera import Camera, pixel_ray_directions, project
from animsynth.nodes.kernels.mesh import face_normals, vertex_normals
from animsynth.nodes.kernels.parallel import available_cores, forked_map
from animsynth.nodes.kernels.raycast import MISS, Scene, open3d_module
from animsynth.nodes.kernels.shading import ambient_occlusion, headlight

BACKGROUND = np.array([1.0, 1.0, 1.0], dtype=np.float32)
TILE = 4  # pixels a side of the tiles that decide where rays are cast (8: 9% more rays)
# Colour difference to a neighbour (0-1 per channel) past which a pixel is antialiased.
EDGE_CONTRAST = 0.06
# Sub-pixel offsets of the extra rays at edges: a rotated grid, which resolves near-
# horizontal and near-vertical edges into four levels each.
SUBSAMPLES = np.array([[-0.125, -0.375], [0.375, -0.125], [0.125, 0.375], [-0.375, 0.125]])
OCCLUSION_STRENGTH = 0.45  # brightness lost where every ambient ray is blocked
# Panels from which a render is shared out over forked processes: forking a process as
# big as the bench's session (850 MB) took 0.13 s, more than a second core saves on a
# filmstrip's few panels, far less than on a movie's frames.
FORK_PANELS = 16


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


def render_panels(panels: list[Panel], workers: int | None = None) -> Rendered:
    """Render panels by ray casting, several at once on several cores.

    Parameters
    ----------
    panels : list of Panel, all of one picture size
    workers : int or None, processes drawing at once; None: one a core this
        process may use for FORK_PANELS panels or more (a movie), else one.
        The images do not depend on it.

    Returns
    -------
    Rendered, one image per panel
    """
    sizes = {(p.camera.width, p.camera.height) for p in panels}
    if len(sizes) > 1:
        raise ValueError("all panels of one render must have the same size")
    if not panels:
        return Rendered([], renderer_name())
    ((width, height),) = sizes
    camera = panels[0].camera
    # A movie's or a filmstrip's panels share one camera: their rays through the pixel
    # centres are computed once.
    shared = len(panels) > 1 and all(p.camera is camera for p in panels)
    rays = centre_rays(camera) if shared else None
    if workers is None:
        workers = available_cores() if len(panels) >= FORK_PANELS else 1
    images = forked_map(lambda i: render_panel(panels[i], rays), len(panels), (height, width, 3),
                        np.uint8, workers)
    return Rendered(list(images), renderer_name())


def pixel_rays(camera: Camera, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Unit directions of the rays from the eye through picture positions.

    Parameters
    ----------
    camera : Camera
    x, y : (p,) float arrays, picture positions in pixels (centres at half-integers,
        y downwards, as :func:`camera.project`)

    Returns
    -------
    (3, p) float32 array, a row per coordinate
    """
    # float32: what Embree takes.
    return pixel_ray_directions(camera, x, y).astype(np.float32)


def centre_rays(camera: Camera) -> np.ndarray:
    """The rays through every pixel centre, row by row.

    Returns
    -------
    (3, camera.height * camera.width) float32 array, unit, column y * width + x
    holding the ray of pixel (x, y): :func:`pixel_rays` at (x + 0.5, y + 0.5)
    """
    ys, xs = np.divmod(np.arange(camera.height * camera.width), camera.width)
    return pixel_rays(camera, xs + 0.5, ys + 0.5)


def covered_pixels(camera: Camera, positions: np.ndarray, faces: np.ndarray,
                   tile: int = TILE) -> np.ndarray:
    """Flat indices of the pixels that faces may cover: the tiles their boxes touch.

    Rays elsewhere would all miss; on a picture that frames a whole animation
    a frame's mesh covers a third of it or less. Each face's screen box, one
    pixel larger (for the sub-pixel rays at edges), is marked on the grid of
    ``tile``-pixel tiles by its four corners in a difference array, summed up
    along rows and columns: no loop over faces nor over the tiles a box covers.

    Parameters
    ----------
    camera : Camera
    positions : (n, 3) float array
    faces : (m, 3) int array; faces not wholly in front of the camera are left out
    tile : int, tile size in pixels

    Returns
    -------
    (p,) int64 array of y * width + x, each pixel once, tile by tile
    """
    width, height = camera.width, camera.height
    pixels, depth = project(camera, positions)
    # Corner by corner, (3, m) and elementwise: numpy's reductions over three values
    # are many times slower.
    corners = np.ascontiguousarray(faces.T)
    front = depth[corners] > 0
    corners = corners[:, front[0] & front[1] & front[2]]
    columns, rows = -(-width // tile), -(-height // tile)
    low, high = [], []
    for coordinate, last in ((pixels[:, 0], columns - 1), (pixels[:, 1], rows - 1)):
        at = np.ascontiguousarray(coordinate)[corners]
        first = np.floor((np.minimum(np.minimum(at[0], at[1]), at[2]) - 1) / tile)
        final = np.floor((np.maximum(np.maximum(at[0], at[1]), at[2]) + 1) / tile)
        low.append(np.maximum(first, 0).astype(np.int64))
        high.append(np.minimum(final, last).astype(np.int64))
    keep = (low[0] <= high[0]) & (low[1] <= high[1])
    (x0, y0), (x1, y1) = [a[keep] for a in low], [a[keep] + 1 for a in high]
    stride = columns + 1
    corner_ids = np.concatenate([y0 * stride + x0, y0 * stride + x1, y1 * stride + x0,
                                 y1 * stride + x1])
    signs = np.repeat([1.0, -1.0, -1.0, 1.0], len(x0))
    boxes = np.bincount(corner_ids, signs, minlength=(rows + 1) * stride).reshape(rows + 1, stride)
    ty, tx = np.nonzero(boxes.cumsum(axis=0).cumsum(axis=1)[:rows, :columns] > 0.5)
    dy, dx = np.divmod(np.arange(tile * tile), tile)
    x = tx[:, None] * tile + dx  # (t, tile * tile)
    y = ty[:, None] * tile + dy
    inside = (x < width) & (y < height)
    return (y * width + x)[inside]


class Surface:
    """What shading a panel's hits needs, computed once per panel (float32: 8-bit output).

    Per-vertex values are the rows of one (k, n) table, interpolated at the
    hits in one pass: the ambient light (a row, with occlusion; NaN until a
    hit needs the vertex), the normal (3 rows, smooth shading) and the colour
    (3 rows, vertex colours), in that order.

    Parameters
    ----------
    panel : Panel
    scene : Scene of its mesh
    """

    def __init__(self, panel: Panel, scene: Scene) -> None:
        self.panel = panel
        self.scene = scene
        self.positions = np.asarray(panel.positions, np.float64)
        faces = np.asarray(panel.faces)
        self.corners = np.ascontiguousarray(faces.T)  # (3, m): a row per corner
        self.normals = vertex_normals(self.positions, faces)
        rows = [np.full((1, len(self.positions)), np.nan)] if panel.occlusion else []
        if panel.smooth:
            rows.append(self.normals.T)
        if panel.vertex_colors is not None:
            rows.append(np.asarray(panel.vertex_colors, np.float64).T)
        self.vertex_values = np.vstack(rows or [np.zeros((0, len(self.positions)))]).astype(np.float32)
        self.face_normals = (None if panel.smooth else
                             np.ascontiguousarray(face_normals(self.positions, faces).T, np.float32))
        if panel.vertex_colors is None:
            colours = np.asarray(panel.face_colors, np.float32)
            self.face_colors = (colours.reshape(3, 1) if colours.ndim == 1
                                else np.ascontiguousarray(colours.T))

    def _light(self, corners: np.ndarray) -> None:
        """Ambient light of the vertices among ``corners`` (3, h) that have none yet:
        eight occlusion rays a vertex, cast only where a hit needs them."""
        light = self.vertex_values[0]
        needed = np.zeros(len(light), dtype=bool)
        needed[corners.ravel()] = True
        needed &= np.isnan(light)
        vertices = np.flatnonzero(needed)
        if len(vertices):
            seen = ambient_occlusion(self.scene, self.positions[vertices], self.normals[vertices])
            light[vertices] = 1 - OCCLUSION_STRENGTH * (1 - seen)

    def shade(self, directions: np.ndarray) -> np.ndarray:
        """Colour seen along rays from the eye.

        Parameters
        ----------
        directions : (3, p) float32 array, unit, a row per coordinate

        Returns
        -------
        (3, p) float32 array in [0, 1], BACKGROUND where a ray misses
        """
        panel = self.panel
        hits = self.scene.cast(panel.camera.eye, directions.T, unit=True)
        colour = np.empty(directions.shape, dtype=np.float32)
        colour[:] = BACKGROUND[:, None]
        hit = np.flatnonzero(hits.face != MISS)
        face = hits.face[hit]
        u, v = hits.uv[:, 0][hit], hits.uv[:, 1][hit]
        # np.take along rows, not table[:, index]: numpy's mixed indexing is several times slower.
        corners = np.take(self.corners, face, axis=1)  # (3, h)
        if panel.occlusion:
            self._light(corners)
        # The barycentric mix of every row of per-vertex values at the hits: (k, h).
        table = self.vertex_values
        mixed = ((1 - u - v) * np.take(table, corners[0], axis=1) + u * np.take(table, corners[1], axis=1)
                 + v * np.take(table, corners[2], axis=1))
        first = 1 if panel.occlusion else 0
        normals = mixed[first:first + 3] if panel.smooth else np.take(self.face_normals, face, axis=1)
        light = headlight(normals, np.take(directions, hit, axis=1))
        if panel.occlusion:
            light *= mixed[0]
        if panel.vertex_colors is not None:
            base = mixed[-3:]
        elif self.face_colors.shape[1] == 1:
            base = self.face_colors
        else:
            base = np.take(self.face_colors, face, axis=1)
        _scatter(colour, hit, np.minimum(base * light, 1.0))
        return colour


def render_panel(panel: Panel, rays: np.ndarray | None = None) -> np.ndarray:
    """Picture of one panel on a white background.

    Parameters
    ----------
    panel : Panel
    rays : (3, height * width) float32 array or None, :func:`centre_rays` of the
        panel's camera when it draws several panels; computed here otherwise

    Returns
    -------
    (camera.height, camera.width, 3) uint8 array
    """
    camera = panel.camera
    width, height = camera.width, camera.height
    image = np.empty((height, width, 3), dtype=np.uint8)
    image[:] = np.tile(_to_bytes(BACKGROUND), (width, 1))  # a whole row: fast, unlike pixel by pixel
    faces = np.asarray(panel.faces)
    positions = np.asarray(panel.positions, np.float64)
    pixels = covered_pixels(camera, positions, faces) if len(faces) else np.zeros(0, np.int64)
    if len(pixels) == 0:
        return image
    # One thread: panels are drawn a process a core, each to the same bytes anywhere.
    surface = Surface(panel, Scene(positions, faces, threads=1))
    ys, xs = np.divmod(pixels, width)
    # Shade only inside the covered rows and columns: elsewhere all is background.
    x0, x1, y0, y1 = xs.min(), xs.max() + 1, ys.min(), ys.max() + 1
    box = np.empty((3, y1 - y0, x1 - x0), dtype=np.float32)
    box[:] = BACKGROUND[:, None, None]
    flat = box.reshape(3, -1)
    directions = (pixel_rays(camera, xs + 0.5, ys + 0.5) if rays is None
                  else np.take(rays, pixels, axis=1))
    _scatter(flat, (ys - y0) * (x1 - x0) + (xs - x0), surface.shade(directions))
    rows, columns = np.nonzero(edge_pixels(box))
    if len(rows):
        # Sample by sample (4, e), so that the four are summed row by row.
        x = (columns[None, :] + (x0 + 0.5) + SUBSAMPLES[:, :1]).ravel()
        y = (rows[None, :] + (y0 + 0.5) + SUBSAMPLES[:, 1:]).ravel()
        extra = surface.shade(pixel_rays(camera, x, y))
        extra = extra.reshape(3, len(SUBSAMPLES), len(rows))
        samples = sum(extra[:, k] for k in range(len(SUBSAMPLES)))
        edges = rows * (x1 - x0) + columns
        _scatter(flat, edges, (np.take(flat, edges, axis=1) + samples) / (len(SUBSAMPLES) + 1))
    # To bytes in place, cast as it is copied into the picture: no more temporaries.
    np.clip(box, 0.0, 1.0, out=box)
    box *= 255
    image[y0:y1, x0:x1] = np.round(box, out=box).transpose(1, 2, 0)
    return image


def _scatter(table: np.ndarray, index: np.ndarray, values: np.ndarray) -> None:
    """``table[:, index] = values`` row by row (numpy's mixed indexing is several times slower).

    Parameters
    ----------
    table : (k, n) array, written in place
    index : (p,) int array
    values : (k, p) array
    """
    for row, value in zip(table, values):
        row[index] = value


def edge_pixels(colour: np.ndarray) -> np.ndarray:
    """Pixels whose colour differs from a 4-neighbour's by more than EDGE_CONTRAST.

    Parameters
    ----------
    colour : (3, h, w) float array, a plane per channel

    Returns
    -------
    (h, w) bool array; both pixels of a contrasting pair are marked
    """
    edge = np.zeros(colour.shape[1:], dtype=bool)
    across, down = (np.abs(np.diff(colour, axis=axis)) > EDGE_CONTRAST for axis in (2, 1))
    across, down = (d[0] | d[1] | d[2] for d in (across, down))
    edge[:, 1:] |= across
    edge[:, :-1] |= across
    edge[1:] |= down
    edge[:-1] |= down
    return edge


def _to_bytes(image: np.ndarray) -> np.ndarray:
    return np.round(np.clip(image, 0.0, 1.0) * 255).astype(np.uint8)
