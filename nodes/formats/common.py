"""Helpers every reader and writer shares: reading a file's bytes with a clear
error, locating the first non-finite value, checking sizes claimed by headers
against what the file holds, and validating what a writer is given."""

from __future__ import annotations

import os
import stat
from pathlib import Path

import numpy as np

from animsynth.nodes.errors import InvalidInput
from animsynth.nodes.mesh import Animation, Mesh, check_mesh

PathLike = str | os.PathLike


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


def frame_rate(times: np.ndarray) -> float:
    """Frames per second implied by evenly spaced frame times, 24 when they imply none.

    Point caches and glTF store times as float32, which cannot hold 1/24 exactly;
    the rate is taken over the whole span and rounded to 4 decimals so that
    24, 30 or 23.976 come back as written.

    Parameters
    ----------
    times : (k,) float array of seconds

    Returns
    -------
    float
    """
    span = float(times[-1]) - float(times[0]) if len(times) >= 2 else 0.0
    return round((len(times) - 1) / span, 4) if span > 0 else 24.0
