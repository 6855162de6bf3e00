"""A z-buffer triangle rasterizer in numpy: the renderer that always works.

No Python loop runs over faces or pixels. Every face is expanded into the
pixels of its screen bounding box (``np.repeat`` over the box sizes), each
candidate pixel gets barycentric coordinates from the face's edge
functions, those outside the triangle are dropped, and the nearest
candidate of every pixel wins (``np.minimum.at`` into the depth buffer).
Faces are processed in chunks of bounded total box area, so memory stays
bounded however large the picture or the faces are. Colours and depth are
interpolated perspective-correctly. Edges are antialiased by rendering at
``supersample`` times the resolution and averaging blocks of pixels.
"""

from __future__ import annotations

import numpy as np

from animsynth.nodes.render.camera import Camera, project

SUPERSAMPLE = 2
CANDIDATES_PER_CHUNK = 1_000_000  # ~150 MB of temporaries at most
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
    planes = _screen_planes(corners, corner_depth[face_ids])
    counts = w * h
    owner = np.repeat(np.arange(len(face_ids)), counts)
    local = np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts)
    dx, dy = local % w[owner], local // w[owner]
    px, py = x0[owner] + dx, y0[owner] + dy
    # Every quantity below is a plane over the screen: value = A x + B y + C at pixel centres.
    coefficients = planes[owner]  # (c', 3 quantities, 3 coefficients)
    values = (coefficients[:, :, 0] * (px + 0.5)[:, None] + coefficients[:, :, 1] * (py + 0.5)[:, None]
              + coefficients[:, :, 2])
    l1, l2, inverse_depth = values.T
    # A small tolerance closes cracks along edges shared by two faces.
    inside = (l1 >= -1e-9) & (l2 >= -1e-9) & (l1 + l2 <= 1 + 1e-9)
    owner, l1, l2 = owner[inside], l1[inside], l2[inside]
    depth, pixel = 1.0 / inverse_depth[inside], (py * width + px)[inside]
    np.minimum.at(nearest, pixel, depth)
    win = depth <= nearest[pixel]
    face = face_ids[owner[win]]
    # Perspective-correct colour: barycentrics over depth, renormalised, are linear in 1/depth.
    weights = np.stack([1 - l1[win] - l2[win], l1[win], l2[win]], axis=1) / corner_depth[face]
    weights *= depth[win, None]
    color[pixel[win]] = np.einsum("wc,wcj->wj", weights, corner_colors[face].astype(np.float32))


def _screen_planes(corners: np.ndarray, depth: np.ndarray) -> np.ndarray:
    """Plane coefficients over the screen of two barycentrics and of 1 / depth.

    Parameters
    ----------
    corners : (c, 3, 2) float array, pixel coordinates of face corners a, b, c
    depth : (c, 3) float array, their depths

    Returns
    -------
    (c, 3, 3) float64 array: for barycentric l1 (weight of b), l2 (weight of c) and
    1 / depth, the coefficients (A, B, C) of A x + B y + C; zero-area faces get
    NaN, so that no pixel is inside them.
    """
    a, b, c = corners[:, 0], corners[:, 1], corners[:, 2]
    ab, ac = b - a, c - a
    area = ab[:, 0] * ac[:, 1] - ac[:, 0] * ab[:, 1]
    with np.errstate(divide="ignore", invalid="ignore"):
        l1 = np.stack([ac[:, 1], -ac[:, 0]], axis=1) / area[:, None]
        l2 = np.stack([-ab[:, 1], ab[:, 0]], axis=1) / area[:, None]
    inverse = 1.0 / depth
    slopes = np.stack([l1, l2, l1 * (inverse[:, 1:2] - inverse[:, 0:1])
                       + l2 * (inverse[:, 2:3] - inverse[:, 0:1])], axis=1)  # (c, 3, 2)
    offsets = -np.einsum("cqk,ck->cq", slopes, a)
    offsets[:, 2] += inverse[:, 0]
    return np.concatenate([slopes, offsets[:, :, None]], axis=2)
