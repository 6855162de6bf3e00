"""Binary glTF 2.0 (.glb): an animation as morph targets played frame by frame.

Layout written by :func:`write_glb`: one scene, one node, one mesh with one
triangle primitive. Its ``POSITION`` is the reference mesh; morph target i
holds the displacement of frame i from the reference (float32, with the
min/max that glTF requires for ``POSITION`` accessors); a mesh far from the
origin is stored around its center, which is then the node's translation.
One animation has one ``weights`` channel whose sampler times are ``i / fps``
and whose weight vector at time i is the unit vector e_i, so frame i shows
exactly at time i;
with ``LINEAR`` interpolation (the default) the weights cross-fade, which is
linear interpolation of the vertex positions between frames, with ``STEP``
each frame holds until the next. The mesh's default weights show frame 0.
Target names (``frame_0000`` ...) are in ``mesh.extras.targetNames``, where
three.js and Blender look for them. The weights output has k * k floats, so
the file grows quadratically with the frame count (4 MB of weights at 1000
frames). No axis conversion: coordinates are written as given (glTF is +Y up).

:func:`read_glb` reads such files back (and any .glb whose first mesh's first
primitive has one morph target per frame): frames = base + node translation +
target i.
"""

from __future__ import annotations

import json
import struct

import numpy as np

from animsynth.nodes.errors import InvalidInput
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

    Positions and displacements are float32, as glTF requires. A reference
    that float32 does not hold (see :mod:`.common`: a mesh far from the origin)
    is stored around its bounding-box center, and the center is the node's
    ``translation``, a float64 number in the JSON. Frames that float32
    displacements still cannot hold (frames moving far from the reference)
    give a :class:`~.common.PrecisionWarning`.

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
    reference = animation.reference.vertices
    size = mesh_size(animation.reference)
    # A mesh far from the origin is stored around its center, the offset in float64 JSON.
    offset = np.zeros(3)
    if float32_error(reference) > FLOAT32_TOLERANCE * size:
        offset = (reference.min(axis=0) + reference.max(axis=0)) / 2
    base = (reference - offset).astype("<f4")
    displacements = (animation.frames - reference).astype("<f4")
    error = float(np.abs(base.astype(np.float64) + offset + displacements - animation.frames).max())
    if error > FLOAT32_TOLERANCE * size:
        warn_float32_only(path, error, size)
    k = animation.n_frames
    blobs = [
        animation.reference.faces.astype("<u4"),
        base,
        displacements,
        (np.arange(k) / animation.fps).astype("<f4"),
        np.eye(k, dtype="<f4"),
    ]
    document = _document(animation, base, displacements, blobs[3], interpolation,
                         [b.nbytes for b in blobs], offset)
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
    translation: np.ndarray,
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
    translation : (3,) float64 offset of the node, written only when not zero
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
        "nodes": [{"mesh": 0, "name": "animsynth",
                   **({"translation": translation.tolist()} if translation.any() else {})}],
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
    Animation: reference = the primitive's POSITION (plus the ``translation`` of
    the first node showing the mesh, which :func:`write_glb` uses for meshes far
    from the origin; its rotation, scale and matrix, and parent nodes, are not
    applied) and indices; frame i = reference + target i's POSITION.

    Raises
    ------
    InvalidInput
        naming the chunk or JSON field: not a glb, truncated chunks, a missing or
        mistyped mesh, primitive, target, node translation, accessor or bufferView
        field, a non-triangle primitive, accessor ranges outside the binary chunk,
        sparse accessors, NaN/Inf positions or times, targets that share data.
    """
    data = read_bytes(path)
    document, binary = _chunks(path, data)
    json_document = _Json(path, document)
    primitive = ("meshes", 0, "primitives", 0)
    json_document.get(*primitive, kind=dict)
    mode = json_document.get(*primitive, "mode", kind=int, default=_TRIANGLES)
    if mode != _TRIANGLES:
        raise InvalidInput(f"{path}: field 'meshes[0].primitives[0].mode' is {mode}, "
                           "only triangles (4) are supported")
    targets = json_document.get(*primitive, "targets", kind=list, default=[])
    if not targets:
        raise InvalidInput(f"{path}: field 'meshes[0].primitives[0].targets' is empty: "
                           "no morph targets, so no frames")
    base = _accessor(json_document, binary, json_document.get(*primitive, "attributes", "POSITION",
                                                              kind=int), "VEC3", (_FLOAT,))
    n = len(base)
    indices = json_document.get(*primitive, "indices", kind=int, default=None)
    if indices is None:
        faces = np.arange(n - n % 3)
    else:
        faces = _accessor(json_document, binary, indices, "SCALAR", (5121, 5123, _UINT))
        if len(faces) % 3:
            raise InvalidInput(f"{path}: field 'accessors[{indices}].count' is {len(faces)}, "
                               "not a multiple of 3 (triangle corners)")
    with np.errstate(invalid="ignore"):  # signaling NaNs become NaNs, rejected below
        reference = base.astype(np.float64) + _translation(json_document)
    faces = faces.astype(np.int64).reshape(-1, 3)
    check_mesh(reference, faces, name=str(path))
    claimed = len(targets) * n * 12
    if claimed > len(binary):
        raise InvalidInput(f"{path}: field 'meshes[0].primitives[0].targets': {len(targets)} "
                           f"targets of {n} vertices need {claimed} bytes, the binary chunk has "
                           f"{len(binary)} (targets sharing data are not supported)")
    frames = np.empty((len(targets), n, 3))
    for i in range(len(targets)):
        index = json_document.get(*primitive, "targets", i, "POSITION", kind=int)
        with np.errstate(invalid="ignore"):
            frames[i] = _accessor(json_document, binary, index, "VEC3", (_FLOAT,), count=n)
    with np.errstate(invalid="ignore"):
        frames += reference
    bad = first_nonfinite(frames)
    if bad is not None:
        raise InvalidInput(f"{path}: field 'meshes[0].primitives[0].targets[{bad[0]}]': vertex "
                           f"{bad[1]} has a NaN or Inf displacement")
    return Animation(Mesh(reference, faces), frames, _rate(json_document, binary) if fps is None else fps)


_MISSING = object()
_EXPECTED = {dict: "an object", list: "an array", int: "an integer >= 0", str: "a string"}


class _Json:
    """A glTF JSON document whose fields are looked up with type checks and named in errors."""

    def __init__(self, path: PathLike, document: dict) -> None:
        self.path = path
        self.document = document

    def get(self, *keys: str | int, kind: type, default: object = _MISSING) -> object:
        """The field at ``keys`` (``"meshes", 0, "primitives"``), which must be of ``kind``.

        Parameters
        ----------
        keys : object keys (str) and array indices (int), from the document's root
        kind : dict, list, int (meaning an integer >= 0, not a bool) or str
        default : returned when the last field is absent; without it, absence is an error

        Raises
        ------
        InvalidInput
            naming the field, when it (or a field on the way) is absent or of another type.
        """
        value = self.document
        for depth, key in enumerate(keys):
            if isinstance(value, dict) and isinstance(key, str) and key in value:
                value = value[key]
            elif isinstance(value, list) and isinstance(key, int) and 0 <= key < len(value):
                value = value[key]
            elif depth == len(keys) - 1 and default is not _MISSING and isinstance(value, dict):
                return default
            else:
                raise InvalidInput(f"{self.path}: field '{self.name(keys[: depth + 1])}' is missing")
        if kind is int:
            ok = isinstance(value, int) and not isinstance(value, bool) and value >= 0
        else:
            ok = isinstance(value, kind)
        if not ok:
            shown = json.dumps(value)[:40] if not isinstance(value, float) else repr(value)
            raise InvalidInput(f"{self.path}: field '{self.name(keys)}' is {shown}, "
                               f"expected {_EXPECTED[kind]}")
        return value

    @staticmethod
    def name(keys: tuple) -> str:
        """``meshes[0].primitives`` for the keys ("meshes", 0, "primitives")."""
        text = ""
        for key in keys:
            text += f"[{key}]" if isinstance(key, int) else (f".{key}" if text else str(key))
        return text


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
    except (ValueError, UnicodeDecodeError, RecursionError) as error:
        raise InvalidInput(f"{path}: JSON chunk is not valid JSON ({str(error)[:80]})") from None
    if not isinstance(document, dict):
        raise InvalidInput(f"{path}: JSON chunk is not an object")
    return document, chunks.get(_BIN_CHUNK, b"")


def _accessor(
    document: _Json, binary: bytes, index: int, kind: str, component_types: tuple[int, ...],
    count: int | None = None,
) -> np.ndarray:
    """The values of one accessor as a (count,) or (count, components) array.

    Parameters
    ----------
    document : the glTF JSON
    binary : the binary chunk
    index : int, the accessor
    kind : str, its required type ("SCALAR", "VEC3")
    component_types : the glTF component types allowed
    count : int, optional, the number of values required

    Raises
    ------
    InvalidInput
        naming the accessor field that is missing, mistyped or points outside the binary chunk.
    """
    path = document.path
    where = f"{path}: field 'accessors[{index}]"
    accessor = document.get("accessors", index, kind=dict)
    if document.get("accessors", index, "type", kind=str) != kind or "sparse" in accessor:
        raise InvalidInput(f"{where}': expected a dense {kind} accessor")
    component = document.get("accessors", index, "componentType", kind=int)
    if component not in component_types:
        raise InvalidInput(f"{where}.componentType' is {component}, expected one of "
                           f"{', '.join(map(str, component_types))}")
    found = document.get("accessors", index, "count", kind=int)
    if count is not None and found != count:
        raise InvalidInput(f"{where}.count' is {found}, expected {count} (one per vertex)")
    view_index = document.get("accessors", index, "bufferView", kind=int)
    view_offset = document.get("bufferViews", view_index, "byteOffset", kind=int, default=0)
    view_length = document.get("bufferViews", view_index, "byteLength", kind=int)
    dtype = np.dtype("<" + _COMPONENT_TYPES[component])
    element = dtype.itemsize * _COMPONENTS[kind]
    stride = document.get("bufferViews", view_index, "byteStride", kind=int, default=element)
    start = view_offset + document.get("accessors", index, "byteOffset", kind=int, default=0)
    end = start + stride * (found - 1) + element if found else start
    if stride < element or end > min(view_offset + view_length, len(binary)):
        raise InvalidInput(f"{where}': bytes {start}..{end} (stride {stride}) lie outside its "
                           f"bufferView or the binary chunk ({len(binary)} bytes)")
    if found == 0:
        return np.zeros((0, _COMPONENTS[kind]) if kind != "SCALAR" else 0, dtype=dtype)
    rows = np.ndarray((found, _COMPONENTS[kind]), dtype=dtype, buffer=binary, offset=start,
                      strides=(stride, dtype.itemsize))
    return rows.reshape(found) if kind == "SCALAR" else rows


def _translation(document: _Json) -> np.ndarray:
    """The (3,) ``translation`` of the first node showing mesh 0, zeros when it has none."""
    nodes = document.document.get("nodes")
    showing = [i for i, node in enumerate(nodes if isinstance(nodes, list) else [])
               if isinstance(node, dict) and node.get("mesh") == 0]
    if not showing or "translation" not in nodes[showing[0]]:
        return np.zeros(3)
    value = document.get("nodes", showing[0], "translation", kind=list)
    if len(value) != 3 or not all(isinstance(v, (int, float)) and not isinstance(v, bool)
                                  and np.isfinite(v) for v in value):
        raise InvalidInput(f"{document.path}: field 'nodes[{showing[0]}].translation' is "
                           f"{str(value)[:60]}, expected 3 finite numbers")
    return np.array(value, dtype=np.float64)


def _rate(document: _Json, binary: bytes) -> float:
    """Frames per second from the first animation's first sampler times, else 24."""
    samplers = document.document.get("animations")
    if not (isinstance(samplers, list) and samplers and isinstance(samplers[0], dict)
            and samplers[0].get("samplers")):
        return 24.0
    times = document.get("animations", 0, "samplers", 0, "input", kind=int)
    return frame_rate(_accessor(document, binary, times, "SCALAR", (_FLOAT,)),
                      f"{document.path}: field 'accessors[{times}]'")
