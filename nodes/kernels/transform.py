"""Rigid and scaling transforms of a mesh, to bring meshes into a common frame."""

from __future__ import annotations

import numpy as np

from animsynth.nodes.kernels.errors import InvalidInput
from animsynth.nodes.kernels.rotations import axis_angle_quaternions, matrices_from_quaternions


def transformed_vertices(vertices: np.ndarray, scale: np.ndarray, axis: np.ndarray,
                         angle: float, translation: np.ndarray) -> np.ndarray:
    """Vertices scaled per axis, then rotated, then translated.

    Parameters
    ----------
    vertices : (n, 3) float array
    scale : (3,) float array, factors along x, y, z (nonzero)
    axis : (3,) float array, rotation axis (any length but zero when angle != 0)
    angle : float, radians, right-hand rule
    translation : (3,) float array

    Returns
    -------
    (n, 3) float64 array
    """
    scale = np.asarray(scale, dtype=np.float64)
    if scale.shape != (3,) or not np.all(np.isfinite(scale)) or np.any(scale == 0):
        raise InvalidInput(f"scale {scale.tolist()} must be three finite, nonzero factors")
    rotation = np.eye(3)
    if angle != 0:
        rotation = matrices_from_quaternions(axis_angle_quaternions(np.asarray(axis, float), angle))
    return (vertices * scale) @ rotation.T + np.asarray(translation, dtype=np.float64)
