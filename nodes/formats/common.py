"""Helpers every reader and writer shares: reading a file's bytes with a clear
error, locating the first non-finite value, checking sizes claimed by headers
against what the file holds, validating what a writer is given, and choosing
the precision it stores coordinates at.

Precision rule of every writer: coordinates are stored as float32 when float32
holds the shape, that is when rounding to float32 moves no coordinate by more
than ``FLOAT32_TOLERANCE`` (16 float32 epsilons, about 1.9e-6) of the mesh's
bounding-box diagonal, which is the case for any mesh within some 30 of its
sizes of the origin. Otherwise (a mesh translated far from the origin) OBJ,
PLY and NPZ store float64; glTF stores the mesh around its center and the
center as the node's float64 translation (and warns if the frames' float32
displacements still lose more, for frames far from the reference); PC2 and
MDD, which can only hold float32, write it anyway with a
:class:`PrecisionWarning`.
"""

from __future__ import annotations

import os
import stat
import warnings
from pathlib import Path

import numpy as np
import scipy.sparse as sp

from animsynth.nodes.kernels.errors import InvalidInput
from animsynth.nodes.kernels.mesh import (
    Animation,
    Mesh,
    bounding_box_diagonal,
    check_mesh,
    face_cross_products,
)

PathLike = str | os.PathLike

# Float32 is precise enough when its rounding error is within this fraction of the shape's size.
FLOAT32_TOLERANCE = 16 * float(np.finfo(np.float32).eps)


class PrecisionWarning(UserWarning):
    """A writer stored coordinates at a precision that changes the shape (float32-only formats)."""


def read_bytes(path: PathLike) -> bytes:
    """The whole content of a file.

    Raises
    ------
    InvalidInput
        the file is missing, a folder, a FIFO or device (which would never end), or
        unreadable.
    """
    try:
        check_regular_file(path)
        return Path(path).read_bytes()
    except FileNotFoundError:
        raise InvalidInput(f"{path}: no such file") from None
    except IsADirectoryError:
        raise InvalidInput(f"{path}: is a folder, expected a file") from None
    except OSError as error:
        raise InvalidInput(f"{path}: cannot read ({error.strerror})") from None


def check_regular_file(path: PathLike) -> None:
    """Refuse a FIFO, a device or a socket, whose reading would never end.

    Raises
    ------
    InvalidInput
        ``path`` exists and is neither a regular file nor a folder.
    OSError
        ``path`` cannot be looked at (missing, no permission).
    """
    mode = os.stat(path).st_mode
    if not (stat.S_ISREG(mode) or stat.S_ISDIR(mode)):
        raise InvalidInput(f"{path}: not a regular file (a FIFO or a device); give a file")


def first_nonfinite(array: np.ndarray) -> tuple[int, ...] | None:
    """Index of the first NaN or Inf entry of an array, or None if all are finite.

    Parameters
    ----------
    array : (...) float array

    Returns
    -------
    tuple of ints, one per axis, or None.
    """
    bad = ~np.isfinite(array)
    if not bad.any():
        return None
    return tuple(int(i) for i in np.unravel_index(int(np.argmax(bad)), array.shape))


def check_claimed_size(
    path: PathLike, field: str, claimed: int, available: int, unit: str = "bytes"
) -> None:
    """Reject a header whose counts need more bytes than the file has, before allocating.

    Parameters
    ----------
    path : the file, for the message
    field : str, the header field(s) making the claim
    claimed : int, units the header's counts need at least
    available : int, units the file holds after the header
    unit : str, what is counted ("bytes", or "values" for text bodies)

    Raises
    ------
    InvalidInput
        ``claimed > available``.
    """
    if claimed > available:
        raise InvalidInput(
            f"{path}: header field {field}: needs at least {claimed} {unit} but the file "
            f"holds {available} after its header (truncated file or wrong count)"
        )


def check_mesh_to_write(path: PathLike, mesh: Mesh) -> None:
    """Refuse to write a mesh no reader could use (NaN, bad indices, no faces).

    Raises
    ------
    InvalidInput
        naming the file that was not written.
    """
    check_mesh(mesh.vertices, mesh.faces, name=f"{path}: not written: mesh")


def check_animation_to_write(path: PathLike, animation: Animation) -> None:
    """Refuse to write an animation with an unusable reference or non-finite frames.

    Raises
    ------
    InvalidInput
        naming the file that was not written and the first bad frame and vertex.
    """
    check_mesh_to_write(path, animation.reference)
    bad = first_nonfinite(animation.frames)
    if bad is not None:
        raise InvalidInput(
            f"{path}: not written: frame {bad[0]}, vertex {bad[1]} has a NaN or Inf coordinate"
        )
    if animation.n_frames == 0:
        raise InvalidInput(f"{path}: not written: the animation has no frames")
    if not (np.isfinite(animation.fps) and animation.fps > 0):
        raise InvalidInput(f"{path}: not written: fps is {animation.fps}, expected > 0")


def frame_rate(times: np.ndarray, where: str) -> float:
    """Frames per second implied by evenly spaced frame times, 24 when they imply none.

    Point caches and glTF store times as float32, which cannot hold 1/24 exactly;
    the rate is taken over the whole span and rounded to 4 decimals so that
    24, 30 or 23.976 come back as written. Fewer than two frames, or times that
    do not increase (some exporters write zeros), imply no rate.

    Parameters
    ----------
    times : (k,) float array of seconds
    where : str, the file and field holding the times, for messages

    Returns
    -------
    float, finite and > 0

    Raises
    ------
    InvalidInput
        a NaN or Inf time, or times so far apart that the rate rounds to 0.
    """
    bad = first_nonfinite(times)
    if bad is not None:
        raise InvalidInput(f"{where}: frame time {bad[0]} is {times[bad]}, expected seconds")
    span = float(times[-1]) - float(times[0]) if len(times) >= 2 else 0.0
    if not span > 0:
        return 24.0
    rate = round((len(times) - 1) / span, 4)
    if not rate > 0:
        raise InvalidInput(f"{where}: {len(times)} frame times span {span:g} s, which implies "
                           f"{(len(times) - 1) / span:g} frames per second (corrupt times?)")
    return rate


def float32_error(positions: np.ndarray) -> float:
    """The largest change rounding to float32 makes to any coordinate.

    Parameters
    ----------
    positions : (..., 3) float array

    Returns
    -------
    float, 0.0 for float32 values (and for an empty array)
    """
    if positions.size == 0:
        return 0.0
    with np.errstate(over="ignore"):  # beyond float32's range: an infinite error
        rounded = positions.astype(np.float32).astype(np.float64)
    return float(np.abs(rounded - positions).max())


def mesh_size(mesh: Mesh) -> float:
    """The bounding-box diagonal of a mesh, the size precision is measured on."""
    return bounding_box_diagonal(mesh.vertices)


def storage_dtype(size: float, *positions: np.ndarray) -> type:
    """float32 when it holds the positions within ``FLOAT32_TOLERANCE * size``, else float64.

    Parameters
    ----------
    size : float, the shape's size: the bounding-box diagonal of the mesh or reference
    positions : (..., 3) float arrays, everything that is stored with one dtype

    Returns
    -------
    np.float32 or np.float64
    """
    worst = max(float32_error(p) for p in positions)
    return np.float32 if worst <= FLOAT32_TOLERANCE * size else np.float64


def warn_float32_only(path: PathLike, error: float, size: float) -> None:
    """Warn that a float32-only format changed the shape by ``error`` (> tolerance * size).

    Parameters
    ----------
    path : the file written
    error : float, the largest coordinate change float32 made
    size : float, the shape's size
    """
    relative = error / size if size > 0 else float("inf")
    warnings.warn(
        f"{path}: this format stores float32 only, which moves vertices by up to {error:.3g} "
        f"({relative:.2g} of the mesh's size) because the animation lies far from the origin; "
        "write .npz or an OBJ/PLY frame sequence, which store float64, or move the animation "
        "nearer the origin",
        PrecisionWarning, stacklevel=3)


def frame_vertex_normals(positions: np.ndarray, faces: np.ndarray,
                         fallback: np.ndarray | None = None) -> np.ndarray:
    """Unit area-weighted vertex normals of one or several frames at once.

    Parameters
    ----------
    positions : (n, 3) or (k, n, 3) float array
    faces : (m, 3) int array, counter-clockwise
    fallback : (n, 3) float array of unit rows, optional; used where a vertex
        has no normal (no face with area uses it); default +Y

    Returns
    -------
    float64 array of the shape of ``positions``, every row of unit length
    """
    positions = np.asarray(positions, dtype=np.float64)
    n, m = positions.shape[-2], len(faces)
    cross = face_cross_products(positions, faces)  # (..., m, 3)
    incidence = sp.csr_matrix((np.ones(3 * m), (faces.ravel(), np.repeat(np.arange(m), 3))),
                              shape=(n, m))
    frames = cross.reshape(-1, m, 3)
    summed = (incidence @ frames.transpose(1, 0, 2).reshape(m, -1)).reshape(n, -1, 3)
    summed = summed.transpose(1, 0, 2).reshape(positions.shape)
    norm = np.linalg.norm(summed, axis=-1, keepdims=True)
    if fallback is None:
        fallback = np.broadcast_to(np.array([0.0, 1.0, 0.0]), (n, 3))
    return np.where(norm > 0, summed / np.where(norm > 0, norm, 1.0), fallback)
