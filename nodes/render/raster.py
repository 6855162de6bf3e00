"""A z-buffer triangle rasterizer in numpy: the renderer that always works.

No Python loop runs over faces or pixels. Every face is expanded into the
pixels of its screen bounding box (``np.repeat`` over the box sizes), each
candidate pixel gets barycentric coordinates from the face's edge
functions, those outside the triangle are dropped, and the nearest
candidate of every pixel wins (one ``np.lexsort`` by pixel, then depth).
Faces are processed in chunks of bounded total box area, so memory stays
bounded however large the picture or the faces are. Colours and depth are
interpolated perspective-correctly. Edges are antialiased by rendering at
``supersample`` times the resolution and averaging blocks of pixels.
"""

from __future__ import annotations

import numpy as np

from animsynth.nodes.render.camera import Camera, project

SUPERSAMPLE = 3
CANDIDATES_PER_CHUNK = 2_000_000  # ~150 MB of temporaries at most
BACKGROUND = np.array([255, 255, 255], dtype=np.uint8)


def rasterize(
    positions: np.ndarray, faces: np.ndarray, corner_colors: np.ndarray, camera: Camera,
    supersample: int = SUPERSAMPLE,
) -> np.ndarray:
    """Picture of a mesh with given corner colours, on a white background.

    Parameters
    ----------
    positions : (n, 3) float array
    faces : (m, 3) int array
    corner_colors : (m, 3, 3) uint8 array, RGB of every face corner (see ``shading``)
    camera : Camera; its width and height are the picture's
    supersample : int >= 1, samples per pixel along each axis

    Returns
    -------
    (height, width, 3) uint8 array
    """
    width, height = camera.width * supersample, camera.height * supersample
    fine = Camera(camera.eye, camera.center, camera.up, camera.fov, camera.near, camera.far,
                  width, height)
    pixels, depth = project(fine, positions)
    screen, corner_depth = pixels[faces], depth[faces]  # (m, 3, 2), (m, 3)
    visible = np.all((corner_depth > camera.near) & np.isfinite(screen).all(axis=-1), axis=1)
    keep = np.flatnonzero(visible)
    nearest = np.full(width * height, np.inf)
    # float32 halves the largest buffer; 8-bit output needs no more precision.
    color = np.empty((width * height, 3), dtype=np.float32)
    color[:] = BACKGROUND
    for chunk in _chunks(screen[keep], width, height):
        _draw(keep[chunk], screen, corner_depth, corner_colors, width, height, nearest, color)
    image = color.reshape(camera.height, supersample, camera.width, supersample, 3)
    return np.round(image.mean(axis=(1, 3))).astype(np.uint8)


def _pixel_boxes(screen: np.ndarray, width: int, height: int) -> tuple[np.ndarray, ...]:
    """First pixel column and row, and box width and height, whose centres a face may cover.

    Parameters
    ----------
    screen : (m, 3, 2) float array, pixel coordinates of face corners

    Returns
    -------
    x0, y0, box_width, box_height : (m,) int64 arrays; empty boxes have size 0.
    """
    low, high = screen.min(axis=1), screen.max(axis=1)
    # Pixel i's centre is at i + 0.5: it lies in [low, high] for ceil(low - .5) <= i <= floor(high - .5).
    first = np.clip(np.ceil(low - 0.5), 0, [width, height]).astype(np.int64)
    last = np.clip(np.floor(high - 0.5), -1, [width - 1, height - 1]).astype(np.int64)
    size = np.maximum(last - first + 1, 0)
    return first[:, 0], first[:, 1], size[:, 0], size[:, 1]


def _chunks(screen: np.ndarray, width: int, height: int) -> list[np.ndarray]:
    """Index ranges of consecutive faces whose boxes hold about CANDIDATES_PER_CHUNK pixels.

    Parameters
    ----------
    screen : (m, 3, 2) float array

    Returns
    -------
    list of (c,) int arrays into the m faces; faces with empty boxes are left out.
    """
    _, _, w, h = _pixel_boxes(screen, width, height)
    area = w * h
    total = np.cumsum(area)
    bins = total // CANDIDATES_PER_CHUNK
    edges = np.flatnonzero(np.diff(bins)) + 1
    return [c[area[c] > 0] for c in np.split(np.arange(len(screen)), edges) if len(c)]


def _draw(
    face_ids: np.ndarray, screen: np.ndarray, corner_depth: np.ndarray, corner_colors: np.ndarray,
    width: int, height: int, nearest: np.ndarray, color: np.ndarray,
) -> None:
    """Rasterize some faces into the depth and colour buffers, nearest sample winning.

    Parameters
    ----------
    face_ids : (c,) int array, the faces to draw
    screen : (m, 3, 2) float array, corner pixel coordinates of all faces
    corner_depth : (m, 3) float array, positive distances along the view axis
    corner_colors : (m, 3, 3) uint8 array
    nearest : (width * height,) float array, depth buffer, updated in place
    color : (width * height, 3) float array, colour buffer, updated in place
    """
    corners = screen[face_ids]
    x0, y0, w, h = _pixel_boxes(corners, width, height)
    counts = w * h
    owner = np.repeat(np.arange(len(face_ids)), counts)
    local = np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts)
    px = x0[owner] + local % w[owner]
    py = y0[owner] + local // w[owner]
    a, b, c = corners[owner, 0], corners[owner, 1], corners[owner, 2]
    sx, sy = px + 0.5, py + 0.5
    area = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (c[:, 0] - a[:, 0]) * (b[:, 1] - a[:, 1])
    with np.errstate(divide="ignore", invalid="ignore"):
        l1 = ((sx - a[:, 0]) * (c[:, 1] - a[:, 1]) - (c[:, 0] - a[:, 0]) * (sy - a[:, 1])) / area
        l2 = ((b[:, 0] - a[:, 0]) * (sy - a[:, 1]) - (sx - a[:, 0]) * (b[:, 1] - a[:, 1])) / area
    weights = np.stack([1 - l1 - l2, l1, l2], axis=1)
    # A small tolerance closes cracks along edges shared by two faces.
    inside = np.all(weights >= -1e-9, axis=1) & (area != 0)
    owner, weights, pixel = owner[inside], weights[inside], (py * width + px)[inside]
    # Perspective-correct interpolation: barycentrics are linear in screen space for 1/depth.
    inverse = weights / corner_depth[face_ids[owner]]
    depth = 1.0 / inverse.sum(axis=1)
    order = np.lexsort((depth, pixel))
    first = np.ones(len(order), dtype=bool)
    first[1:] = pixel[order[1:]] != pixel[order[:-1]]
    win = order[first]
    win = win[depth[win] < nearest[pixel[win]]]
    rgb = corner_colors[face_ids[owner[win]]].astype(np.float64)  # (w, 3, 3)
    nearest[pixel[win]] = depth[win]
    color[pixel[win]] = np.einsum("wc,wcj->wj", inverse[win], rgb) * depth[win, None]
