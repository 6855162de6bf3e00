"""Colours of the faces and the headlight that shades them.

Shading is computed here, once, for both renderers: every corner of every
face gets its final colour (face colour times a headlight term) and the
renderers only interpolate. open3d then draws with its unlit shader and no
post-processing, which writes vertex colours to the picture verbatim, so a
heat map shows exactly the colours of :func:`animsynth.nodes.indicator.blue_to_red`
whichever renderer drew it.

The headlight sits at the eye: a surface facing the camera is brightest and
one seen edge-on is darkest, which outlines silhouettes and makes the shape
read without a lighting setup. It is two-sided, so open meshes and faces
wound the wrong way are lit too.
"""

from __future__ import annotations

import numpy as np

from animsynth.nodes.errors import InvalidInput
from animsynth.nodes.mesh import face_normals, vertex_normals

AMBIENT = 0.35  # light a surface seen edge-on still gets, so dark colours stay legible
CLAY = np.array([0.74, 0.77, 0.82])  # a plain mesh: light blue-grey, reads well on white
PAIR_COLORS = (np.array([0.55, 0.70, 0.90]), np.array([0.93, 0.68, 0.45]))  # left, right
FLEXIBLE_GREY = np.array([0.80, 0.80, 0.80])
UNSELECTED_FADE = 0.65  # how far unselected parts are mixed towards white
GOLDEN = 0.618033988749895  # hue step between consecutive parts: never two similar neighbours


def headlight(positions: np.ndarray, faces: np.ndarray, eye: np.ndarray, smooth: bool) -> np.ndarray:
    """Brightness of every face corner lit by a light at the eye.

    Parameters
    ----------
    positions : (n, 3) float array
    faces : (m, 3) int array
    eye : (3,) float array, the camera (and light) position
    smooth : bool, vertex normals (smooth) or face normals (flat)

    Returns
    -------
    (m, 3) float64 array in [AMBIENT, 1]; degenerate faces get AMBIENT.
    """
    corners = positions[faces]
    if smooth:
        normals = vertex_normals(positions, faces)[faces]
    else:
        normals = np.broadcast_to(face_normals(positions, faces)[:, None, :], corners.shape)
    to_eye = eye - corners
    to_eye /= np.maximum(np.linalg.norm(to_eye, axis=-1, keepdims=True), np.finfo(float).tiny)
    facing = np.abs(np.einsum("mcj,mcj->mc", normals, to_eye))
    return AMBIENT + (1 - AMBIENT) * facing


def shade_corners(
    positions: np.ndarray, faces: np.ndarray, face_colors: np.ndarray, eye: np.ndarray,
    smooth: bool,
) -> np.ndarray:
    """Final colour of every face corner, ready to rasterize.

    Parameters
    ----------
    positions : (n, 3) float array
    faces : (m, 3) int array
    face_colors : (m, 3) or (3,) float array in [0, 1], RGB
    eye : (3,) float array
    smooth : bool, see :func:`headlight`

    Returns
    -------
    (m, 3, 3) uint8 array: face, corner, RGB.
    """
    colors = np.broadcast_to(np.asarray(face_colors, dtype=np.float64), (len(faces), 3))
    lit = colors[:, None, :] * headlight(positions, faces, eye, smooth)[:, :, None]
    return np.round(np.clip(lit, 0.0, 1.0) * 255).astype(np.uint8)


def hsv_to_rgb(hsv: np.ndarray) -> np.ndarray:
    """RGB of HSV colours.

    Parameters
    ----------
    hsv : (p, 3) float array in [0, 1]: hue, saturation, value

    Returns
    -------
    (p, 3) float64 array in [0, 1]
    """
    h, s, v = np.asarray(hsv, dtype=np.float64).T
    # Each channel is v minus a clipped triangle wave of the hue (sector offsets 5, 3, 1).
    k = (np.array([5.0, 3.0, 1.0])[None, :] + 6 * h[:, None]) % 6
    wave = np.clip(np.minimum(k, 4 - k), 0, 1)
    return v[:, None] - v[:, None] * s[:, None] * wave


def part_palette(count: int) -> np.ndarray:
    """``count`` distinct saturated colours, consecutive ones far apart in hue.

    Parameters
    ----------
    count : int

    Returns
    -------
    (count, 3) float64 array in [0, 1]
    """
    index = np.arange(count)
    hue = (0.58 + index * GOLDEN) % 1.0  # start at a blue so part 0 is not a warning red
    saturation = np.where(index % 2 == 0, 0.75, 0.55)
    value = np.where(index % 3 == 2, 0.75, 0.95)
    return hsv_to_rgb(np.stack([hue, saturation, value], axis=1))


def partition_colors(
    labels: np.ndarray, stiff: np.ndarray | None = None, selected: np.ndarray | None = None,
) -> np.ndarray:
    """Colour of every face of a partition: a colour per stiff part, grey when flexible.

    Parameters
    ----------
    labels : (m,) int array, part per face; negative labels are flexible faces
    stiff : (m,) bool array or None; False marks flexible faces whatever their label
    selected : (m,) bool array or None; unselected faces are faded towards white so
        the selection stands out, all faces are vivid when None

    Returns
    -------
    (m, 3) float64 array in [0, 1]
    """
    labels = np.asarray(labels)
    if labels.ndim != 1 or not np.issubdtype(labels.dtype, np.integer):
        raise InvalidInput(f"partition labels must be an (m,) int array, got {labels.dtype} "
                           f"{labels.shape}")
    flexible = labels < 0 if stiff is None else (labels < 0) | ~np.asarray(stiff, dtype=bool)
    parts, rank = np.unique(labels, return_inverse=True)
    colors = part_palette(len(parts))[rank.reshape(-1)]
    colors[flexible] = FLEXIBLE_GREY
    if selected is not None:
        fade = ~np.asarray(selected, dtype=bool)
        colors[fade] = colors[fade] + UNSELECTED_FADE * (1 - colors[fade])
    return colors
