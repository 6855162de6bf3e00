"""Colours of the faces and the light that shades them.

The light is a headlight, at the eye: a surface facing the camera is
brightest and one seen edge-on is darkest, which outlines silhouettes and
makes the shape read without a lighting setup. It is two-sided, so open
meshes and faces wound the wrong way are lit too. Creases and the insides
of folds are darkened by ambient occlusion per vertex (:func:`ambient_occlusion`),
which separates a leg from the body behind it. The light only scales
brightness, so a heat map keeps the hues of
:func:`animsynth.nodes.kernels.shading.blue_to_red`.
"""

from __future__ import annotations

import numpy as np

from animsynth.nodes.kernels.errors import InvalidInput

# Blue, cyan, green, yellow, red at evenly spaced values: the paper's Fig. 3 ramp.
_RAMP = np.array([[0, 0, 1], [0, 1, 1], [0, 1, 0], [1, 1, 0], [1, 0, 0]], dtype=float)


def blue_to_red(values: np.ndarray) -> np.ndarray:
    """RGB colour of every value, blue at 0 through cyan, green, yellow to red at 1.

    Parameters
    ----------
    values : (m,) float array; clipped to [0, 1], NaN shown as 0

    Returns
    -------
    (m, 3) float64 array in [0, 1]
    """
    t = np.clip(np.nan_to_num(np.asarray(values, dtype=float)), 0.0, 1.0)
    stops = np.linspace(0.0, 1.0, len(_RAMP))
    return np.stack([np.interp(t, stops, _RAMP[:, c]) for c in range(3)], axis=1)

AMBIENT = 0.35  # light a surface seen edge-on still gets, so dark colours stay legible
CLAY = np.array([0.74, 0.77, 0.82])  # a plain mesh: light blue-grey, reads well on white
PAIR_COLORS = (np.array([0.55, 0.70, 0.90]), np.array([0.93, 0.68, 0.45]))  # left, right
FLEXIBLE_GREY = np.array([0.80, 0.80, 0.80])
UNSELECTED_FADE = 0.65  # how far unselected parts are mixed towards white
GOLDEN = 0.618033988749895  # hue step between consecutive parts: never two similar neighbours
# Ambient occlusion: rays per vertex and how far they look (a fraction of the mesh's
# diagonal: creases and nearby limbs darken, not the whole body).
OCCLUSION_RAYS = 8
OCCLUSION_REACH = 0.08


def headlight(normals: np.ndarray, directions: np.ndarray) -> np.ndarray:
    """Brightness of surface points lit by a light at the eye.

    Parameters
    ----------
    normals : (3, p) float array, a row per coordinate, any length (interpolated
        normals are shorter than one; zero ones are lit as seen edge-on)
    directions : (3, p) float array, unit view rays from the eye to the points

    Returns
    -------
    (p,) array in [AMBIENT, 1], of the inputs' float type
    """
    n, d = normals, directions  # rows of coordinates: sums over 3 without a reduction
    along = np.abs(n[0] * d[0] + n[1] * d[1] + n[2] * d[2])
    length = np.sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2])
    facing = np.divide(along, length, out=np.zeros_like(along), where=length > 0)
    return AMBIENT + (1 - AMBIENT) * np.minimum(facing, 1.0)


def hemisphere_directions(count: int) -> np.ndarray:
    """``count`` cosine-weighted directions about +z, spread evenly (a Fibonacci spiral).

    Returns
    -------
    (count, 3) float64 array of unit vectors with z > 0
    """
    i = np.arange(count) + 0.5
    radius = np.sqrt(i / count)  # cosine weighting: uniform on the disc, lifted
    angle = np.pi * (3 - np.sqrt(5)) * i
    return np.column_stack([radius * np.cos(angle), radius * np.sin(angle),
                            np.sqrt(1 - radius ** 2)])


def ambient_occlusion(scene, positions: np.ndarray, normals: np.ndarray,
                      rays: int = OCCLUSION_RAYS, reach: float = OCCLUSION_REACH) -> np.ndarray:
    """Share of the sky every vertex sees, within ``reach`` of the mesh's size.

    Each vertex casts ``rays`` cosine-weighted rays about its outward normal;
    a ray blocked closer than ``reach`` times the diagonal darkens it. Rays
    start a thousandth of the diagonal off the surface so that a vertex does
    not occlude itself.

    Parameters
    ----------
    scene : raycast.Scene of the mesh
    positions : (n, 3) float array
    normals : (n, 3) float array, unit vertex normals (zero rows: unoccluded)
    rays : int, rays per vertex
    reach : float, fraction of the bounding-box diagonal

    Returns
    -------
    (n,) float64 array in [0, 1]; 1 where nothing is near
    """
    # Coordinate rows (3, v) throughout: numpy is several times slower on rows of three.
    normals = np.asarray(normals, dtype=np.float64)
    nx, ny, nz = normals.T
    usable = np.flatnonzero(nx * nx + ny * ny + nz * nz > 0.25)
    n = np.stack([nx[usable], ny[usable], nz[usable]])
    # A tangent frame per vertex: the normal crossed with x (or with y, for normals near
    # x), normalized, then the normal crossed with that.
    near_x = np.abs(n[0]) >= 0.9
    zero = np.zeros(len(usable))
    tangent = np.stack([np.where(near_x, -n[2], zero), np.where(near_x, zero, n[2]),
                        np.where(near_x, n[0], -n[1])])
    tangent /= np.sqrt(tangent[0] ** 2 + tangent[1] ** 2 + tangent[2] ** 2)
    bitangent = np.stack([n[1] * tangent[2] - n[2] * tangent[1], n[2] * tangent[0] - n[0] * tangent[2],
                          n[0] * tangent[1] - n[1] * tangent[0]])
    local = hemisphere_directions(rays)  # (rays, 3)
    # Ray by ray, then vertex by vertex: (3, rays, v).
    directions = (local[:, 0, None] * tangent[:, None] + local[:, 1, None] * bitangent[:, None]
                  + local[:, 2, None] * n[:, None])
    origins = np.tile(np.asarray(positions, dtype=np.float64)[usable], (rays, 1))
    blocked = scene.occluded(origins, directions.reshape(3, -1).T, 1e-3 * scene.scale,
                             reach * scene.scale).reshape(rays, len(usable))
    seen = np.ones(len(positions))
    seen[usable] = 1 - sum(row.astype(np.float64) for row in blocked) / rays
    return seen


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
