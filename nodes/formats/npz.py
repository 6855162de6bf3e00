"""NumPy ``.npz`` meshes (``vertices``, ``faces``) and animations (``reference``,
``faces``, ``frames``, optional ``fps``: the format of ``data/gallop/*.npz``).

Arrays are loaded without pickle. Each array's header is read first and its
claimed size compared with the archive member's size (and, for compressed
members, with what deflate can expand to) before the array is allocated.
Writers store int32 faces and float32 coordinates, as the published files do,
or float64 coordinates where float32 would change the shape (a mesh far from
the origin; the rule is in :mod:`.common`).
"""

from __future__ import annotations

import zipfile
import zlib

import numpy as np

from animsynth.graph.scratch import write_npz
from animsynth.nodes.formats.atomic import atomic_write
from animsynth.nodes.formats.common import (
    PathLike,
    check_animation_to_write,
    check_mesh_to_write,
    check_regular_file,
    first_nonfinite,
    mesh_size,
    storage_dtype,
)
from animsynth.nodes.kernels.errors import InvalidInput
from animsynth.nodes.kernels.mesh import Animation, Mesh, check_mesh

# Deflate cannot expand data by more than about 1032:1; anything claiming more is corrupt.
_DEFLATE_MAX_RATIO = 1032


def read_mesh_npz(path: PathLike) -> Mesh:
    """Read a mesh from an .npz with ``vertices`` (n, 3) and ``faces`` (m, 3).

    An animation file (``reference`` instead of ``vertices``) gives its rest pose.

    Parameters
    ----------
    path : the .npz file

    Returns
    -------
    Mesh

    Raises
    ------
    InvalidInput
        a missing or mistyped array, NaN/Inf coordinates, bad face indices.
    """
    with _open(path) as archive:
        names = _names(archive)
        key = "vertices" if "vertices" in names or "reference" not in names else "reference"
        vertices = _array(archive, path, key, "f", (-1, 3))
        faces = _array(archive, path, "faces", "iu", (-1, 3))
    check_mesh(vertices, faces, name=f"{path}: array '{key}'")
    return Mesh(vertices, faces)


def read_animation_npz(path: PathLike, fps: float | None = None) -> Animation:
    """Read an animation .npz with ``reference`` (n, 3), ``faces`` (m, 3), ``frames`` (k, n, 3).

    Parameters
    ----------
    path : the .npz file
    fps : float, optional; overrides the file's ``fps`` (default 24 when it has none)

    Returns
    -------
    Animation

    Raises
    ------
    InvalidInput
        a missing or mistyped array, frames whose vertex count differs from the
        reference, no frames, NaN/Inf values (naming frame and vertex), an ``fps``
        that is not a positive number.
    """
    with _open(path) as archive:
        reference = _array(archive, path, "reference", "f", (-1, 3))
        faces = _array(archive, path, "faces", "iu", (-1, 3))
        frames = _array(archive, path, "frames", "f", (-1, len(reference), 3))
        stored_fps = _array(archive, path, "fps", "fiu", ()) if "fps" in _names(archive) else None
    check_mesh(reference, faces, name=f"{path}: array 'reference'")
    if len(frames) == 0:
        raise InvalidInput(f"{path}: array 'frames' has shape {frames.shape}: no frames")
    bad = first_nonfinite(frames)
    if bad is not None:
        raise InvalidInput(f"{path}: array 'frames': frame {bad[0]}, vertex {bad[1]} "
                           "has a NaN or Inf coordinate")
    if fps is None:
        fps = float(stored_fps) if stored_fps is not None else 24.0
        if not (np.isfinite(fps) and fps > 0):
            raise InvalidInput(f"{path}: array 'fps' is {fps}, expected frames per second > 0")
    return Animation(Mesh(reference, faces), frames, fps)


# What zipfile and numpy raise on damaged archives: corrupt flag bits read as
# encryption (RuntimeError) or an unknown compression method (NotImplementedError),
# a broken deflate stream (zlib.error), truncation (EOFError).
ARCHIVE_ERRORS = (zipfile.BadZipFile, OSError, ValueError, EOFError, RuntimeError,
                  NotImplementedError, zlib.error)


def _open(path: PathLike) -> zipfile.ZipFile:
    try:
        check_regular_file(path)
        return zipfile.ZipFile(path)
    except FileNotFoundError:
        raise InvalidInput(f"{path}: no such file") from None
    except ARCHIVE_ERRORS as error:
        raise InvalidInput(f"{path}: not a valid .npz archive ({error})") from None


def _names(archive: zipfile.ZipFile) -> set[str]:
    return {name.removesuffix(".npy") for name in archive.namelist()}


def _array(
    archive: zipfile.ZipFile, path: PathLike, key: str, kinds: str, shape: tuple[int, ...]
) -> np.ndarray:
    """One array of the archive, checked for dtype kind and shape before it is loaded.

    Parameters
    ----------
    archive : the open .npz
    path : the file, for messages
    key : the array's name
    kinds : str, allowed numpy dtype kinds ("f", "iu", ...)
    shape : expected shape; -1 matches any length

    Returns
    -------
    the array, float64 for float arrays
    """
    where = f"{path}: array '{key}'"
    try:
        info = archive.getinfo(key + ".npy")
    except KeyError:
        raise InvalidInput(f"{path}: has no array '{key}' (it has: "
                           f"{', '.join(sorted(_names(archive))) or 'nothing'})") from None
    try:
        with archive.open(info) as member:
            version = np.lib.format.read_magic(member)
            if version == (1, 0):
                found, _, dtype = np.lib.format.read_array_header_1_0(member)
            elif version == (2, 0):
                found, _, dtype = np.lib.format.read_array_header_2_0(member)
            else:
                raise InvalidInput(f"{where}: unsupported .npy format version {version}")
            _check_header(where, info, found, dtype, kinds, shape)
            member.seek(0)
            array = np.lib.format.read_array(member, allow_pickle=False)
    except InvalidInput:
        raise
    except ARCHIVE_ERRORS as error:
        raise InvalidInput(f"{where}: cannot be read ({error})") from None
    if array.dtype.kind != "f":
        return array
    # Signaling NaNs and float128 values beyond float64 become NaN/Inf, which callers reject.
    with np.errstate(invalid="ignore", over="ignore"):
        return array.astype(np.float64)


def _check_header(
    where: str, info: zipfile.ZipInfo, found: tuple, dtype: np.dtype, kinds: str, shape: tuple
) -> None:
    """Reject a wrong dtype or shape, or a size the archive member cannot hold."""
    if dtype.kind not in kinds or dtype.hasobject:
        raise InvalidInput(f"{where}: has dtype {dtype}, expected "
                           f"{'a float' if kinds == 'f' else 'an integer or float'} array")
    if len(found) != len(shape) or any(s not in (-1, f) for s, f in zip(shape, found)):
        expected = "(" + ", ".join("*" if s == -1 else str(s) for s in shape) + ")"
        raise InvalidInput(f"{where}: has shape {found}, expected {expected}")
    claimed = int(np.prod(found, dtype=object)) * dtype.itemsize
    limit = info.file_size
    if info.compress_type != zipfile.ZIP_STORED:
        limit = min(limit, info.compress_size * _DEFLATE_MAX_RATIO)
    if claimed > limit:
        raise InvalidInput(f"{where}: header claims {claimed} bytes but the archive holds "
                           f"at most {limit} for it (corrupt file)")


def write_mesh_npz(path: PathLike, mesh: Mesh) -> None:
    """Write a mesh as .npz with ``vertices`` (n, 3) and int32 ``faces`` (m, 3).

    Vertices are float32 when float32 holds the mesh (see :mod:`.common`), else
    float64; either reads back exactly.

    Raises
    ------
    InvalidInput
        an unusable mesh; nothing is written.
    """
    check_mesh_to_write(path, mesh)
    dtype = storage_dtype(mesh_size(mesh), mesh.vertices)
    with atomic_write(path) as file:
        write_npz(file, {"vertices": mesh.vertices.astype(dtype),
                         "faces": mesh.faces.astype(np.int32)})


def write_animation_npz(path: PathLike, animation: Animation) -> None:
    """Write an animation as .npz: ``reference`` (n, 3) and ``frames`` (k, n, 3), int32
    ``faces`` (m, 3), float64 scalar ``fps``. Uncompressed, for speed.

    Positions are float32 when float32 holds both the reference and the frames
    (see :mod:`.common`), else float64; either reads back exactly.

    Raises
    ------
    InvalidInput
        an unusable reference or non-finite frames; nothing is written.
    """
    check_animation_to_write(path, animation)
    reference = animation.reference
    dtype = storage_dtype(mesh_size(reference), reference.vertices, animation.frames)
    with atomic_write(path) as file:
        write_npz(file, {"reference": reference.vertices.astype(dtype),
                         "faces": reference.faces.astype(np.int32),
                         "frames": animation.frames.astype(dtype),
                         "fps": np.float64(animation.fps)})
