"""Turning polygon lists (as OBJ, PLY and OFF store faces) into triangles, vectorized."""

from __future__ import annotations

import numpy as np


def ragged_positions(sizes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Where each item of concatenated variable-length groups sits.

    Parameters
    ----------
    sizes : (p,) int array, the length of every group

    Returns
    -------
    group : (sum(sizes),) int64 array, the group of every item
    within : (sum(sizes),) int64 array, the item's index inside its group
    """
    sizes = np.asarray(sizes, dtype=np.int64)
    group = np.repeat(np.arange(len(sizes)), sizes)
    offsets = np.cumsum(sizes) - sizes
    within = np.arange(len(group)) - offsets[group]
    return group, within


def fan_triangulate(corners: np.ndarray, sizes: np.ndarray) -> np.ndarray:
    """Split polygons into triangles fanning out from each polygon's first corner.

    Parameters
    ----------
    corners : (sum(sizes),) int array, the vertex ids of all polygons, one after another
    sizes : (p,) int array, corners per polygon, each at least 3

    Returns
    -------
    (sum(sizes - 2), 3) int64 array; polygon (a, b, c, d) gives (a, b, c), (a, c, d),
    in polygon order, so triangles keep the polygons' orientation.
    """
    sizes = np.asarray(sizes, dtype=np.int64)
    corners = np.asarray(corners, dtype=np.int64)
    polygon, within = ragged_positions(sizes - 2)
    first = (np.cumsum(sizes) - sizes)[polygon]
    return np.stack(
        [corners[first], corners[first + within + 1], corners[first + within + 2]], axis=1
    )
