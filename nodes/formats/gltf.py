"""Binary glTF 2.0 (.glb): an animation as morph targets played frame by frame.

Layout written by :func:`write_glb`: one scene, one node, one mesh with one
triangle primitive. Its ``POSITION`` is the reference mesh; morph target i
holds the displacement of frame i from the reference (float32, with the
min/max that glTF requires for ``POSITION`` accessors). One animation has one
``weights`` channel whose sampler times are ``i / fps`` and whose weight
vector at time i is the unit vector e_i, so frame i shows exactly at time i;
with ``LINEAR`` interpolation (the default) the weights cross-fade, which is
linear interpolation of the vertex positions between frames, with ``STEP``
each frame holds until the next. The mesh's default weights show frame 0.
Target names (``frame_0000`` ...) are in ``mesh.extras.targetNames``, where
three.js and Blender look for them. The weights output has k * k floats, so
the file grows quadratically with the frame count (4 MB of weights at 1000
frames). No axis conversion: coordinates are written as given (glTF is +Y up).

:func:`read_glb` reads such files back (and any .glb whose first mesh's first
primitive has one morph target per frame): frames = base + target i.
"""

from __future__ import annotations

import json
import struct

import numpy as np

from animsynth.nodes.errors import InvalidInput
from animsynth.nodes.formats.atomic import atomic_write
from animsynth.nodes.formats.common import (
    PathLike,
    check_animation_to_write,
    frame_rate,
    read_bytes,
)
from animsynth.nodes.mesh import Animation, Mesh, check_mesh

_MAGIC = b"glTF"
_JSON_CHUNK = 0x4E4F534A
_BIN_CHUNK = 0x004E4942
_FLOAT, _UINT = 5126, 5125
_ARRAY_BUFFER, _ELEMENT_ARRAY_BUFFER = 34962, 34963
_TRIANGLES = 4
_COMPONENTS = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4}
_COMPONENT_TYPES = {5120: "i1", 5121: "u1", 5122: "i2", 5123: "u2", 5125: "u4", 5126: "f4"}
INTERPOLATIONS = ("LINEAR", "STEP")


def write_glb(path: PathLike, animation: Animation, interpolation: str = "LINEAR") -> None:
    """Write an animation as a binary glTF 2.0 file with one morph target per frame.

    Parameters
    ----------
    path : the .glb file, replaced atomically
    animation : Animation with a (n, 3) reference, (m, 3) faces and (k, n, 3) frames
    interpolation : "LINEAR" (positions interpolate between frames) or "STEP"

    Raises
    ------
    InvalidInput
        an unknown interpolation, an unusable reference or non-finite frames;
        nothing is written.
    """
    if interpolation not in INTERPOLATIONS:
        raise InvalidInput(f"{path}: not written: interpolation '{interpolation}', "
                           f"expected one of {', '.join(INTERPOLATIONS)}")
    check_animation_to_write(path, animation)
    base = animation.reference.vertices.astype("<f4")
    displacements = (animation.frames - animation.reference.vertices).astype("<f4")
    k = animation.n_frames
    blobs = [
        animation.reference.faces.astype("<u4"),
        base,
        displacements,
        (np.arange(k) / animation.fps).astype("<f4"),
        np.eye(k, dtype="<f4"),
    ]
    document = _document(animation, base, displacements, blobs[3], interpolation,
                         [b.nbytes for b in blobs])
    json_chunk = _padded(json.dumps(document, separators=(",", ":")).encode(), b" ")
    bin_length = sum(_aligned(b.nbytes) for b in blobs)
    total = 12 + 8 + len(json_chunk) + 8 + bin_length
    with atomic_write(path) as file:
        file.write(struct.pack("<4sII", _MAGIC, 2, total))
        file.write(struct.pack("<II", len(json_chunk), _JSON_CHUNK))
        file.write(json_chunk)
        file.write(struct.pack("<II", bin_length, _BIN_CHUNK))
        for blob in blobs:
            file.write(blob.tobytes())
            file.write(bytes(_aligned(blob.nbytes) - blob.nbytes))


def _document(
    animation: Animation,
    base: np.ndarray,
    displacements: np.ndarray,
    times: np.ndarray,
    interpolation: str,
    sizes: list[int],
) -> dict:
    """The glTF JSON for the blobs [indices, base, displacements, times, weights].

    Parameters
    ----------
    animation : the animation written
    base : (n, 3) float32 reference positions
    displacements : (k, n, 3) float32 frame minus reference
    times : (k,) float32 sampler times
    interpolation : "LINEAR" or "STEP"
    sizes : byte sizes of the five blobs, in order
    """
    k, n = displacements.shape[:2]
    offsets = np.concatenate([[0], np.cumsum([_aligned(s) for s in sizes])])[:-1]
    views = [{"buffer": 0, "byteOffset": int(o), "byteLength": int(s)}
             for o, s in zip(offsets, sizes)]
    views[0]["target"] = _ELEMENT_ARRAY_BUFFER
    for view in views[1:3]:
        # Several accessors share the targets' view, so glTF requires an explicit stride.
        view.update(target=_ARRAY_BUFFER, byteStride=12)
    low, high = displacements.min(axis=1), displacements.max(axis=1)
    accessors = [
        {"bufferView": 0, "componentType": _UINT, "count": 3 * animation.reference.n_faces,
         "type": "SCALAR"},
        {"bufferView": 1, "componentType": _FLOAT, "count": n, "type": "VEC3",
         "min": base.min(axis=0).tolist(), "max": base.max(axis=0).tolist()},
        *({"bufferView": 2, "byteOffset": 12 * n * i, "componentType": _FLOAT, "count": n,
           "type": "VEC3", "min": low[i].tolist(), "max": high[i].tolist()} for i in range(k)),
        {"bufferView": 3, "componentType": _FLOAT, "count": k, "type": "SCALAR",
         "min": [float(times[0])], "max": [float(times[-1])]},
        {"bufferView": 4, "componentType": _FLOAT, "count": k * k, "type": "SCALAR"},
    ]
    times_accessor, weights_accessor = k + 2, k + 3
    primitive = {"attributes": {"POSITION": 1}, "indices": 0, "mode": _TRIANGLES,
                 "targets": [{"POSITION": 2 + i} for i in range(k)]}
    return {
        "asset": {"version": "2.0", "generator": "animsynth"},
        "scene": 0,
        "scenes": [{"nodes": [0]}],
        "nodes": [{"mesh": 0, "name": "animsynth"}],
        "meshes": [{"primitives": [primitive], "weights": [1.0] + [0.0] * (k - 1),
                    "extras": {"targetNames": [f"frame_{i:04d}" for i in range(k)]}}],
        "animations": [{
            "name": "frames",
            "samplers": [{"input": times_accessor, "output": weights_accessor,
                          "interpolation": interpolation}],
            "channels": [{"sampler": 0, "target": {"node": 0, "path": "weights"}}],
        }],
        "buffers": [{"byteLength": int(sum(_aligned(s) for s in sizes))}],
        "bufferViews": views,
        "accessors": accessors,
    }


def _aligned(size: int) -> int:
    """``size`` rounded up to a multiple of 4, as glTF requires for chunks and views."""
    return (size + 3) // 4 * 4


def _padded(data: bytes, pad: bytes) -> bytes:
    return data + pad * (_aligned(len(data)) - len(data))


def read_glb(path: PathLike, fps: float | None = None) -> Animation:
    """Read an animation from a .glb whose first primitive has one morph target per frame.

    Parameters
    ----------
    path : the .glb file
    fps : float, optional; overrides the rate of the first animation's sampler
        times (default 24 when it has fewer than two)

    Returns
    -------
    Animation: reference = the primitive's POSITION and indices, frame i =
    POSITION + target i's POSITION.

    Raises
    ------
    InvalidInput
        naming the chunk or JSON field: not a glb, truncated chunks, a missing
        mesh, primitive, targets or accessor, a non-triangle primitive,
        accessor ranges outside the binary chunk, sparse accessors.
    """
    data = read_bytes(path)
    document, binary = _chunks(path, data)
    try:
        primitive = document["meshes"][0]["primitives"][0]
        positions_index = primitive["attributes"]["POSITION"]
        targets = primitive.get("targets") or []
    except (KeyError, IndexError, TypeError):
        raise InvalidInput(f"{path}: field 'meshes[0].primitives[0].attributes.POSITION' "
                           "is missing") from None
    if primitive.get("mode", _TRIANGLES) != _TRIANGLES:
        raise InvalidInput(f"{path}: field 'meshes[0].primitives[0].mode' is "
                           f"{primitive['mode']}, only triangles (4) are supported")
    if not targets:
        raise InvalidInput(f"{path}: field 'meshes[0].primitives[0].targets' is empty: "
                           "no morph targets, so no frames")
    base = _accessor(path, document, binary, positions_index, "VEC3").astype(np.float64)
    if "indices" in primitive:
        faces = _accessor(path, document, binary, primitive["indices"], "SCALAR")
    else:
        faces = np.arange(len(base) - len(base) % 3)
    faces = faces.astype(np.int64).reshape(-1, 3)
    check_mesh(base, faces, name=str(path))
    frames = np.stack([base + _accessor(path, document, binary, target.get("POSITION"), "VEC3")
                       for target in targets])
    return Animation(Mesh(base, faces), frames, _rate(path, document, binary) if fps is None else fps)


def _chunks(path: PathLike, data: bytes) -> tuple[dict, bytes]:
    """The JSON document and the binary chunk of a .glb, with bounds checked."""
    if len(data) < 20 or data[:4] != _MAGIC:
        raise InvalidInput(f"{path}: not a binary glTF file (no 'glTF' magic)")
    _, version, length = struct.unpack_from("<4sII", data)
    if version != 2:
        raise InvalidInput(f"{path}: header field 'version' is {version}, expected 2")
    if length > len(data):
        raise InvalidInput(f"{path}: header field 'length' is {length}, the file has "
                           f"{len(data)} bytes (truncated)")
    chunks = {}
    offset = 12
    while offset + 8 <= length:
        size, kind = struct.unpack_from("<II", data, offset)
        if offset + 8 + size > length:
            raise InvalidInput(f"{path}: chunk at byte {offset} claims {size} bytes, past the "
                               f"end of the file (truncated)")
        chunks.setdefault(kind, data[offset + 8 : offset + 8 + size])
        offset += 8 + size
    if _JSON_CHUNK not in chunks:
        raise InvalidInput(f"{path}: no JSON chunk")
    try:
        document = json.loads(chunks[_JSON_CHUNK])
    except (ValueError, UnicodeDecodeError) as error:
        raise InvalidInput(f"{path}: JSON chunk is not valid JSON ({error})") from None
    if not isinstance(document, dict):
        raise InvalidInput(f"{path}: JSON chunk is not an object")
    return document, chunks.get(_BIN_CHUNK, b"")


def _accessor(path: PathLike, document: dict, binary: bytes, index: object, kind: str) -> np.ndarray:
    """The values of one accessor as a (count,) or (count, components) array.

    Raises
    ------
    InvalidInput
        naming the accessor field that is missing or points outside the binary chunk.
    """
    where = f"{path}: field 'accessors[{index}]'"
    try:
        accessor = document["accessors"][index]
        view = document["bufferViews"][accessor["bufferView"]]
        dtype = np.dtype("<" + _COMPONENT_TYPES[accessor["componentType"]])
        count, components = int(accessor["count"]), _COMPONENTS[accessor["type"]]
        start = int(view.get("byteOffset", 0)) + int(accessor.get("byteOffset", 0))
        view_end = int(view.get("byteOffset", 0)) + int(view["byteLength"])
    except (KeyError, IndexError, TypeError, ValueError):
        raise InvalidInput(f"{where}: missing or malformed accessor or bufferView") from None
    if accessor["type"] != kind or "sparse" in accessor:
        raise InvalidInput(f"{where}: expected a dense {kind} accessor")
    element = dtype.itemsize * components
    stride = int(view.get("byteStride", element))
    end = start + stride * (count - 1) + element if count else start
    if count < 0 or start < 0 or stride < element or end > min(view_end, len(binary)):
        raise InvalidInput(f"{where}: bytes {start}..{end} lie outside its bufferView or the "
                           f"binary chunk ({len(binary)} bytes)")
    rows = np.ndarray((count, components), dtype=dtype, buffer=binary, offset=start,
                      strides=(stride, dtype.itemsize))
    return rows.reshape(count) if components == 1 else rows


def _rate(path: PathLike, document: dict, binary: bytes) -> float:
    """Frames per second from the first animation's first sampler times, else 24."""
    try:
        sampler = document["animations"][0]["samplers"][0]
    except (KeyError, IndexError, TypeError):
        return 24.0
    return frame_rate(_accessor(path, document, binary, sampler.get("input"), "SCALAR"))
