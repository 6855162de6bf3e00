"""Point caches: PC2 (3ds Max / Blender) and MDD (LightWave / Blender).

Both hold only vertex positions, frame after frame, so reading one needs the
mesh whose vertices they move. Blender's Mesh Cache modifier reads both.

PC2, little-endian: ``char[12] 'POINTCACHE2\\0'``, ``int32 version (1)``,
``int32 numPoints``, ``float32 startFrame``, ``float32 sampleRate``,
``int32 numSamples``, then ``numSamples * numPoints * 3`` float32.
It stores no playback rate; we write startFrame 0 and sampleRate 1.

MDD, big-endian: ``int32 frames``, ``int32 points``, ``float32 time[frames]``
(seconds), then ``frames * points * 3`` float32. The reader also accepts the
layout of Blender's Python exporter, which writes one extra leading block
(the rest pose) and drops it. No axis conversion is applied to either format.
"""

from __future__ import annotations

import struct

import numpy as np

from animsynth.nodes.formats.atomic import atomic_write
from animsynth.nodes.formats.common import (
    FLOAT32_TOLERANCE,
    PathLike,
    check_animation_to_write,
    first_nonfinite,
    float32_error,
    frame_rate,
    mesh_size,
    read_bytes,
    warn_float32_only,
)
from animsynth.nodes.kernels.errors import InvalidInput
from animsynth.nodes.kernels.mesh import Animation, Mesh

_PC2_HEADER = struct.Struct("<12siiffi")
_PC2_SIGNATURE = b"POINTCACHE2\0"
_MDD_HEADER = struct.Struct(">ii")


def read_pc2(path: PathLike, reference: Mesh, fps: float | None = None) -> Animation:
    """Read a PC2 point cache over a reference mesh.

    Parameters
    ----------
    path : the .pc2 file
    reference : Mesh whose n vertices the cache moves
    fps : float, optional, playback rate (PC2 stores none; default 24)

    Returns
    -------
    Animation with (k, n, 3) frames

    Raises
    ------
    InvalidInput
        naming the header field: a wrong signature or version, negative counts,
        a size that does not match the counts, a point count different from the
        reference's vertex count; or NaN/Inf positions.
    """
    data = read_bytes(path)
    if len(data) < _PC2_HEADER.size:
        raise InvalidInput(f"{path}: {len(data)} bytes, shorter than the "
                           f"{_PC2_HEADER.size}-byte PC2 header")
    signature, version, points, _, _, samples = _PC2_HEADER.unpack_from(data)
    if signature != _PC2_SIGNATURE:
        raise InvalidInput(f"{path}: header field 'signature' is {signature!r}, "
                           f"expected {_PC2_SIGNATURE!r}: not a PC2 file")
    if version != 1:
        raise InvalidInput(f"{path}: header field 'version' is {version}, expected 1")
    frames = _positions(path, data, _PC2_HEADER.size, samples, points, "<f4",
                        ("numSamples", "numPoints"), reference)
    return Animation(reference, frames, 24.0 if fps is None else fps)


def read_mdd(path: PathLike, reference: Mesh, fps: float | None = None) -> Animation:
    """Read an MDD point cache over a reference mesh.

    Parameters
    ----------
    path : the .mdd file
    reference : Mesh whose n vertices the cache moves
    fps : float, optional; overrides the rate implied by the stored frame times
        (default: from the frame times, 24 with fewer than 2 frames)

    Returns
    -------
    Animation with (k, n, 3) frames

    Raises
    ------
    InvalidInput
        naming the header field: negative counts, a size that matches neither
        layout, a point count different from the reference's; or NaN/Inf.
    """
    data = read_bytes(path)
    if len(data) < _MDD_HEADER.size:
        raise InvalidInput(f"{path}: {len(data)} bytes, shorter than the 8-byte MDD header")
    count, points = _MDD_HEADER.unpack_from(data)
    if count < 0:
        raise InvalidInput(f"{path}: header field 'frames' is {count}, expected >= 0")
    check_times = _MDD_HEADER.size + 4 * count
    if check_times > len(data):
        raise InvalidInput(f"{path}: header field 'frames' ({count}) needs {check_times} bytes "
                           f"of frame times, the file has {len(data)}")
    times = np.frombuffer(data, dtype=">f4", count=count, offset=_MDD_HEADER.size)
    block = 12 * max(points, 1)
    # Blender's Python exporter writes the rest pose first as one extra block: skip it.
    extra = len(data) - check_times == block * (count + 1)
    frames = _positions(path, data, check_times + block * extra, count, points, ">f4",
                        ("frames", "points"), reference)
    rate = frame_rate(times, f"{path}: field 'time'") if fps is None else fps
    return Animation(reference, frames, rate)


def _positions(
    path: PathLike,
    data: bytes,
    offset: int,
    frames: int,
    points: int,
    dtype: str,
    fields: tuple[str, str],
    reference: Mesh,
) -> np.ndarray:
    """The (frames, points, 3) float32 block of a point cache, checked against the header.

    Parameters
    ----------
    path : the file, for messages
    data : the whole file
    offset : int, where the positions start
    frames, points : the header's counts
    dtype : the float32 dtype with its byte order
    fields : names of the header fields holding frames and points
    reference : the mesh the cache must match
    """
    if frames < 0 or points < 0:
        raise InvalidInput(f"{path}: header fields '{fields[0]}' = {frames}, "
                           f"'{fields[1]}' = {points}: counts must be >= 0")
    expected = offset + 12 * frames * points
    if expected != len(data):
        raise InvalidInput(
            f"{path}: header fields '{fields[0]}' = {frames}, '{fields[1]}' = {points} need "
            f"{expected} bytes, the file has {len(data)} (truncated or not this format)"
        )
    if points != reference.n_vertices:
        raise InvalidInput(f"{path}: header field '{fields[1]}' is {points}, but the reference "
                           f"mesh has {reference.n_vertices} vertices")
    positions = np.frombuffer(data, dtype=dtype, offset=offset).reshape(frames, points, 3)
    bad = first_nonfinite(positions)
    if bad is not None:
        raise InvalidInput(f"{path}: frame {bad[0]}, vertex {bad[1]} has a NaN or Inf coordinate")
    return positions


def write_pc2(path: PathLike, animation: Animation) -> None:
    """Write an animation's frames as a PC2 point cache (startFrame 0, sampleRate 1).

    Positions are float32, the only type PC2 has; when that changes the shape
    (see :mod:`.common`: frames far from the origin) a
    :class:`~.common.PrecisionWarning` says by how much.

    Raises
    ------
    InvalidInput
        an unusable reference or non-finite frames; nothing is written.
    """
    check_animation_to_write(path, animation)
    _check_float32(path, animation)
    k, n = animation.frames.shape[:2]
    with atomic_write(path) as file:
        file.write(_PC2_HEADER.pack(_PC2_SIGNATURE, 1, n, 0.0, 1.0, k))
        file.write(animation.frames.astype("<f4").tobytes())


def write_mdd(path: PathLike, animation: Animation) -> None:
    """Write an animation's frames as an MDD point cache, frame times i / fps seconds.

    Positions are float32, the only type MDD has; when that changes the shape
    (see :mod:`.common`: frames far from the origin) a
    :class:`~.common.PrecisionWarning` says by how much.

    Raises
    ------
    InvalidInput
        an unusable reference or non-finite frames; nothing is written.
    """
    check_animation_to_write(path, animation)
    _check_float32(path, animation)
    k, n = animation.frames.shape[:2]
    with atomic_write(path) as file:
        file.write(_MDD_HEADER.pack(k, n))
        file.write((np.arange(k) / animation.fps).astype(">f4").tobytes())
        file.write(animation.frames.astype(">f4").tobytes())


def _check_float32(path: PathLike, animation: Animation) -> None:
    """Warn when float32 frames would not hold the animation's shape."""
    size = mesh_size(animation.reference)
    error = float32_error(animation.frames)
    if error > FLOAT32_TOLERANCE * size:
        warn_float32_only(path, error, size)
