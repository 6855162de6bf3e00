"""Binary glTF 2.0 (.glb): an animation as morph targets played frame by frame.

Layout written by :func:`write_glb`. The frames are cut into runs of at most
``targets_per_mesh`` frames (default :data:`TARGETS_PER_MESH`, never more
than :data:`MAX_TARGETS_PER_MESH` = 2048, the texture-layer limit of WebGL
browsers); consecutive runs share their boundary frame. Run j is mesh j,
shown by node j of the one scene:

- every mesh has one triangle primitive with the same ``POSITION`` (the
  reference mesh), unit ``NORMAL`` (its area-weighted vertex normals) and
  indices; morph target i of a mesh holds the frame's displacement from the
  reference (``POSITION``, float32, with the min/max glTF requires) and its
  normals' difference from the reference normals (``NORMAL``);
- one animation, ``frames``, plays the runs one after the other. Its
  ``weights`` channel for node j has keys only at the run's frames (time
  ``i / fps`` for frame i), whose weight vector is the unit vector of frame
  i, stored as a sparse accessor (one 1.0 per key, zeros implied), so the
  file grows linearly with the frame count. With ``LINEAR`` interpolation
  (the default) the weights cross-fade, which is linear interpolation of the
  positions between frames; with ``STEP`` each frame holds until the next;
- when there are several runs, a ``scale`` channel per node with ``STEP``
  interpolation switches the nodes: node j has scale 1 from its run's first
  frame until the next run's first frame and 0 otherwise (its static scale
  is 0 for j > 0, so a viewer that does not play the animation shows
  frame 0). The shared boundary frame makes the cross-fade between the last
  frame of a run and the next run's first frame exact.

Target names (``frame_0000`` ...) are in each ``mesh.extras.targetNames``,
where three.js and Blender look for them. A mesh far from the origin is
stored around its center, which is then each node's float64 translation. No
axis conversion: coordinates are written as given (glTF is +Y up).

Looping: glTF stores no loop flag, so this file says nothing about it; the
player decides. The clip lasts ``(k - 1) / fps`` seconds. three.js's
``AnimationMixer`` plays an action with ``THREE.LoopRepeat`` by default, so
the clip loops, jumping from the last frame straight back to frame 0: the
step from the last frame to the first is not played, so a cyclic motion
loses one frame interval at the wrap. Set ``action.setLoop(THREE.LoopOnce)``
and ``action.clampWhenFinished = true`` to play it once. Blender imports the keys
starting at frame 0 while its scene starts at frame 1.

:func:`read_glb` reads such files back, and any .glb whose animation drives
the morph weights of meshes sharing one connectivity: frames are the
positions shown at every key time of the ``weights`` channels (the union of
their sampler inputs), evaluated as a player does (the visible node is the
first with a weights channel whose ``scale``, animated or static, has no
zero component); files without an animation give one frame per morph target
of the first mesh, as before.
"""

from __future__ import annotations

import json
import struct

import numpy as np
import scipy.sparse as sp

from animsynth.nodes.formats.atomic import atomic_write
from animsynth.nodes.formats.common import (
    FLOAT32_TOLERANCE,
    PathLike,
    check_animation_to_write,
    first_nonfinite,
    float32_error,
    frame_rate,
    frame_vertex_normals,
    mesh_size,
    read_bytes,
    warn_float32_only,
)
from animsynth.nodes.kernels.errors import InvalidInput
from animsynth.nodes.kernels.mesh import Animation, Mesh, check_mesh

_MAGIC = b"glTF"
_JSON_CHUNK = 0x4E4F534A
_BIN_CHUNK = 0x004E4942
_FLOAT, _UINT = 5126, 5125
_ARRAY_BUFFER, _ELEMENT_ARRAY_BUFFER = 34962, 34963
_TRIANGLES = 4
_COMPONENTS = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4}
_COMPONENT_TYPES = {5120: "i1", 5121: "u1", 5122: "i2", 5123: "u2", 5125: "u4", 5126: "f4"}
INTERPOLATIONS = ("LINEAR", "STEP")
# WebGL 2 browsers hold morph targets in a texture array of at most 2048 layers.
MAX_TARGETS_PER_MESH = 2048
# three.js also declares one uniform float per target (``morphTargetInfluences``), and
# many GPUs give a vertex shader 1024 uniform vectors, so the default stays well below.
TARGETS_PER_MESH = 512


def write_glb(
    path: PathLike,
    animation: Animation,
    interpolation: str = "LINEAR",
    targets_per_mesh: int = TARGETS_PER_MESH,
) -> None:
    """Write an animation as a binary glTF 2.0 file with one morph target per frame.

    Parameters
    ----------
    path : the .glb file, replaced atomically
    animation : Animation with a (n, 3) reference, (m, 3) faces and (k, n, 3) frames
    interpolation : "LINEAR" (positions interpolate between frames) or "STEP"
    targets_per_mesh : int in 2 .. 2048, the most morph targets one mesh holds;
        longer animations are split over several meshes (see the module docstring)

    Positions and displacements are float32, as glTF requires. A reference
    that float32 does not hold (see :mod:`.common`: a mesh far from the origin)
    is stored around its bounding-box center, and the center is the nodes'
    ``translation``, a float64 number in the JSON. Frames that float32
    displacements still cannot hold (frames moving far from the reference)
    give a :class:`~.common.PrecisionWarning`.

    Raises
    ------
    InvalidInput
        an unknown interpolation, a bad ``targets_per_mesh``, an unusable
        reference or non-finite frames; nothing is written.
    """
    if interpolation not in INTERPOLATIONS:
        raise InvalidInput(f"{path}: not written: interpolation '{interpolation}', "
                           f"expected one of {', '.join(INTERPOLATIONS)}")
    if not (isinstance(targets_per_mesh, int) and 2 <= targets_per_mesh <= MAX_TARGETS_PER_MESH):
        raise InvalidInput(f"{path}: not written: targets_per_mesh is {targets_per_mesh!r}, "
                           f"expected an integer from 2 to {MAX_TARGETS_PER_MESH}")
    check_animation_to_write(path, animation)
    reference = animation.reference.vertices
    faces = animation.reference.faces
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
    base_normals = frame_vertex_normals(reference, faces)
    normals = frame_vertex_normals(animation.frames, faces, fallback=base_normals)
    runs = frame_runs(animation.n_frames, targets_per_mesh)
    builder = _Builder()
    document = _document(builder, animation, base, base_normals.astype("<f4"), displacements,
                         (normals - base_normals).astype("<f4"), runs, interpolation, offset)
    json_chunk = _padded(json.dumps(document, separators=(",", ":")).encode(), b" ")
    bin_length = builder.length
    total = 12 + 8 + len(json_chunk) + 8 + bin_length
    with atomic_write(path) as file:
        file.write(struct.pack("<4sII", _MAGIC, 2, total))
        file.write(struct.pack("<II", len(json_chunk), _JSON_CHUNK))
        file.write(json_chunk)
        file.write(struct.pack("<II", bin_length, _BIN_CHUNK))
        for blob in builder.blobs:
            file.write(blob.tobytes())
            file.write(bytes(_aligned(blob.nbytes) - blob.nbytes))


def frame_runs(k: int, targets_per_mesh: int) -> np.ndarray:
    """First and last frame of each mesh's run of frames; neighbouring runs share one frame.

    Parameters
    ----------
    k : int >= 1, the number of frames
    targets_per_mesh : int >= 2, the most frames a run holds

    Returns
    -------
    (r, 2) int64 array of inclusive [first, last] frames, r = ceil((k - 1) / (targets_per_mesh - 1))
    (1 for k = 1); run j + 1 starts at run j's last frame.
    """
    starts = np.arange(0, max(k - 1, 1), targets_per_mesh - 1)
    return np.stack([starts, np.minimum(starts + targets_per_mesh - 1, k - 1)], axis=1)


class _Builder:
    """The binary chunk under construction: blobs, their bufferViews and accessors."""

    def __init__(self) -> None:
        self.blobs: list[np.ndarray] = []
        self.views: list[dict] = []
        self.accessors: list[dict] = []
        self.length = 0

    def view(self, blob: np.ndarray, **fields) -> int:
        """Append a blob (4-byte aligned) and its bufferView; return the view's index."""
        self.blobs.append(np.ascontiguousarray(blob))
        self.views.append({"buffer": 0, "byteOffset": self.length, "byteLength": int(blob.nbytes),
                           **fields})
        self.length += _aligned(blob.nbytes)
        return len(self.views) - 1

    def accessor(self, **fields) -> int:
        self.accessors.append(fields)
        return len(self.accessors) - 1


def _document(
    builder: _Builder,
    animation: Animation,
    base: np.ndarray,
    base_normals: np.ndarray,
    displacements: np.ndarray,
    normal_changes: np.ndarray,
    runs: np.ndarray,
    interpolation: str,
    translation: np.ndarray,
) -> dict:
    """The glTF JSON, filling ``builder`` with the binary data it refers to.

    Parameters
    ----------
    builder : empty _Builder
    animation : the animation written
    base : (n, 3) float32 reference positions (minus ``translation``)
    base_normals : (n, 3) float32 unit reference normals
    displacements : (k, n, 3) float32 frame minus reference
    normal_changes : (k, n, 3) float32 frame normals minus reference normals
    runs : (r, 2) int first and last frame of each mesh (:func:`frame_runs`)
    interpolation : "LINEAR" or "STEP", of the weights
    translation : (3,) float64 offset of the nodes, written only when not zero
    """
    k, n = displacements.shape[:2]
    b = builder
    faces = animation.reference.faces
    indices = b.accessor(bufferView=b.view(faces.astype("<u4"), target=_ELEMENT_ARRAY_BUFFER),
                         componentType=_UINT, count=faces.size, type="SCALAR")
    vertex_view = {"target": _ARRAY_BUFFER}
    position = b.accessor(bufferView=b.view(base, **vertex_view), componentType=_FLOAT, count=n,
                          type="VEC3", min=base.min(axis=0).tolist(), max=base.max(axis=0).tolist())
    normal = b.accessor(bufferView=b.view(base_normals, **vertex_view), componentType=_FLOAT,
                        count=n, type="VEC3")
    # Several accessors share the targets' views, so glTF requires an explicit stride.
    position_view = b.view(displacements, byteStride=12, **vertex_view)
    normal_view = b.view(normal_changes, byteStride=12, **vertex_view)
    low, high = displacements.min(axis=1), displacements.max(axis=1)
    position_targets = [b.accessor(bufferView=position_view, byteOffset=12 * n * i,
                                   componentType=_FLOAT, count=n, type="VEC3",
                                   min=low[i].tolist(), max=high[i].tolist()) for i in range(k)]
    normal_targets = [b.accessor(bufferView=normal_view, byteOffset=12 * n * i,
                                 componentType=_FLOAT, count=n, type="VEC3") for i in range(k)]
    times = (np.arange(k) / animation.fps).astype("<f4")
    times_view = b.view(times)
    lengths = runs[:, 1] - runs[:, 0] + 1
    # Key i of a run of T frames has weight 1 at target i: entry i * T + i of the T x T output.
    within = np.concatenate([np.arange(t) for t in lengths])
    sparse_indices = (within * np.repeat(lengths, lengths) + within).astype("<u4")
    index_view = b.view(sparse_indices)
    ones_view = b.view(np.ones(int(lengths.max()), dtype="<f4"))
    index_offsets = 4 * (np.cumsum(lengths) - lengths)
    meshes, nodes, samplers, channels = [], [], [], []
    placed = {"translation": translation.tolist()} if translation.any() else {}
    for j, (first, last) in enumerate(runs.tolist()):
        count = last - first + 1
        frames = range(first, last + 1)
        meshes.append({
            "name": f"frames_{first:04d}_{last:04d}",
            "primitives": [{
                "attributes": {"POSITION": position, "NORMAL": normal}, "indices": indices,
                "mode": _TRIANGLES,
                "targets": [{"POSITION": position_targets[i], "NORMAL": normal_targets[i]}
                            for i in frames],
            }],
            "weights": [1.0] + [0.0] * (count - 1),
            "extras": {"targetNames": [f"frame_{i:04d}" for i in frames]},
        })
        nodes.append({"mesh": j, "name": f"animsynth_{j:02d}" if len(runs) > 1 else "animsynth",
                      **placed, **({"scale": [0.0, 0.0, 0.0]} if j > 0 else {})})
        key_times = b.accessor(bufferView=times_view, byteOffset=4 * first, componentType=_FLOAT,
                               count=count, type="SCALAR", min=[float(times[first])],
                               max=[float(times[last])])
        weights = b.accessor(componentType=_FLOAT, count=count * count, type="SCALAR", sparse={
            "count": count,
            "indices": {"bufferView": index_view, "byteOffset": int(index_offsets[j]),
                        "componentType": _UINT},
            "values": {"bufferView": ones_view}})
        samplers.append({"input": key_times, "output": weights, "interpolation": interpolation})
        channels.append({"sampler": len(samplers) - 1, "target": {"node": j, "path": "weights"}})
    if len(runs) > 1:
        _visibility(b, runs, times, samplers, channels)
    return {
        "asset": {"version": "2.0", "generator": "animsynth"},
        "scene": 0,
        "scenes": [{"nodes": list(range(len(runs)))}],
        "nodes": nodes,
        "meshes": meshes,
        "animations": [{"name": "frames", "samplers": samplers, "channels": channels}],
        "buffers": [{"byteLength": b.length}],
        "bufferViews": b.views,
        "accessors": b.accessors,
    }


def _visibility(b: _Builder, runs: np.ndarray, times: np.ndarray, samplers: list,
                channels: list) -> None:
    """STEP ``scale`` channels showing node j from its run's first frame to the next run's."""
    r = len(runs)
    starts = times[runs[:, 0]]
    key_times, key_scales, spans = [], [], []
    for j in range(r):
        keys = [0.0] if j > 0 else []
        values = [0.0] if j > 0 else []
        keys.append(float(starts[j]))
        values.append(1.0)
        if j + 1 < r:
            keys.append(float(starts[j + 1]))
            values.append(0.0)
        spans.append((sum(len(t) for t in key_times), len(keys)))
        key_times.append(keys)
        key_scales.append(values)
    flat_times = np.concatenate([np.array(t, dtype="<f4") for t in key_times])
    flat_scales = np.repeat(np.concatenate(key_scales).astype("<f4"), 3)
    times_view, scales_view = b.view(flat_times), b.view(flat_scales)
    for j, (start, count) in enumerate(spans):
        chunk = flat_times[start:start + count]
        key = b.accessor(bufferView=times_view, byteOffset=4 * start, componentType=_FLOAT,
                         count=count, type="SCALAR", min=[float(chunk.min())],
                         max=[float(chunk.max())])
        value = b.accessor(bufferView=scales_view, byteOffset=12 * start, componentType=_FLOAT,
                           count=count, type="VEC3")
        samplers.append({"input": key, "output": value, "interpolation": "STEP"})
        channels.append({"sampler": len(samplers) - 1, "target": {"node": j, "path": "scale"}})


def _aligned(size: int) -> int:
    """``size`` rounded up to a multiple of 4, as glTF requires for chunks and views."""
    return (size + 3) // 4 * 4


def _padded(data: bytes, pad: bytes) -> bytes:
    return data + pad * (_aligned(len(data)) - len(data))


def read_glb(path: PathLike, fps: float | None = None) -> Animation:
    """Read an animation from a .glb whose animation plays morph targets.

    Parameters
    ----------
    path : the .glb file
    fps : float, optional; overrides the rate of the frame times (default 24
        when there are fewer than two)

    Returns
    -------
    Animation: reference = the first mesh's first primitive's POSITION (plus
    the ``translation`` of the first node showing it, which :func:`write_glb`
    uses for meshes far from the origin; rotations, scales other than the
    visibility switch, matrices and parent nodes are not applied) and indices;
    one frame per key time of the first animation's ``weights`` channels: the
    visible mesh's POSITION plus its targets weighted as a player weights them
    at that time. Without such an animation, frame i = reference + target i
    of the first mesh.

    Raises
    ------
    InvalidInput
        naming the chunk or JSON field: not a glb, truncated chunks, a missing or
        mistyped mesh, primitive, target, node, animation, accessor or bufferView
        field, a non-triangle primitive, animated meshes of another connectivity,
        accessor ranges outside the binary chunk, bad sparse accessors, NaN/Inf
        positions or times, targets that share data, CUBICSPLINE weights, a key
        time at which no animated mesh is visible.
    """
    data = read_bytes(path)
    document, binary = _chunks(path, data)
    json_document = _Json(path, document)
    reference, faces, n = _primitive_mesh(json_document, binary, 0)
    reference = reference + _translation(json_document, 0)
    check_mesh(reference, faces, name=str(path))
    channels = _weights_channels(json_document)
    if not channels:
        frames = _targets(json_document, binary, 0, n) + reference
        rate = _rate(json_document, binary)
    else:
        frames, times = _played_frames(json_document, binary, channels, faces, n)
        rate = frame_rate(times, f"{path}: field 'animations[0]' key times")
    bad = first_nonfinite(frames)
    if bad is not None:
        raise InvalidInput(f"{path}: field 'meshes[0].primitives[0].targets[{bad[0]}]': vertex "
                           f"{bad[1]} has a NaN or Inf displacement")
    return Animation(Mesh(reference, faces), frames, rate if fps is None else fps)


def _primitive_mesh(document: _Json, binary: bytes, mesh: int) -> tuple[np.ndarray, np.ndarray, int]:
    """(n, 3) float64 POSITION, (m, 3) int64 faces and n of a mesh's first primitive."""
    path = document.path
    primitive = ("meshes", mesh, "primitives", 0)
    document.get(*primitive, kind=dict)
    mode = document.get(*primitive, "mode", kind=int, default=_TRIANGLES)
    if mode != _TRIANGLES:
        raise InvalidInput(f"{path}: field 'meshes[{mesh}].primitives[0].mode' is {mode}, "
                           "only triangles (4) are supported")
    targets = document.get(*primitive, "targets", kind=list, default=[])
    if not targets:
        raise InvalidInput(f"{path}: field 'meshes[{mesh}].primitives[0].targets' is empty: "
                           "no morph targets, so no frames")
    base = _accessor(document, binary, document.get(*primitive, "attributes", "POSITION",
                                                    kind=int), "VEC3", (_FLOAT,))
    n = len(base)
    indices = document.get(*primitive, "indices", kind=int, default=None)
    if indices is None:
        faces = np.arange(n - n % 3)
    else:
        faces = _accessor(document, binary, indices, "SCALAR", (5121, 5123, _UINT))
        if len(faces) % 3:
            raise InvalidInput(f"{path}: field 'accessors[{indices}].count' is {len(faces)}, "
                               "not a multiple of 3 (triangle corners)")
    with np.errstate(invalid="ignore"):  # signaling NaNs become NaNs, rejected by check_mesh
        reference = base.astype(np.float64)
    return reference, faces.astype(np.int64).reshape(-1, 3), n


def _targets(document: _Json, binary: bytes, mesh: int, n: int) -> np.ndarray:
    """(T, n, 3) float64 POSITION displacements of a mesh's first primitive's targets."""
    path = document.path
    primitive = ("meshes", mesh, "primitives", 0)
    targets = document.get(*primitive, "targets", kind=list)
    claimed = len(targets) * n * 12
    if claimed > len(binary):
        raise InvalidInput(f"{path}: field 'meshes[{mesh}].primitives[0].targets': {len(targets)} "
                           f"targets of {n} vertices need {claimed} bytes, the binary chunk has "
                           f"{len(binary)} (targets sharing data are not supported)")
    values = np.empty((len(targets), n, 3))
    for i in range(len(targets)):
        index = document.get(*primitive, "targets", i, "POSITION", kind=int)
        with np.errstate(invalid="ignore"):
            values[i] = _accessor(document, binary, index, "VEC3", (_FLOAT,), count=n)
    return values


def _weights_channels(document: _Json) -> list[tuple[int, int]]:
    """(node, sampler) of every ``weights`` channel of the first animation."""
    if not document.document.get("animations"):
        return []
    found = []
    channels = document.get("animations", 0, "channels", kind=list)
    for c in range(len(channels)):
        if document.get("animations", 0, "channels", c, "target", "path", kind=str) == "weights":
            node = document.get("animations", 0, "channels", c, "target", "node", kind=int)
            found.append((node, document.get("animations", 0, "channels", c, "sampler", kind=int)))
    return found


def _played_frames(
    document: _Json, binary: bytes, channels: list[tuple[int, int]], faces: np.ndarray, n: int,
) -> tuple[np.ndarray, np.ndarray]:
    """The (k, n, 3) positions shown at the k key times (seconds) of the weights channels."""
    path = document.path
    keys = [_key_times(document, binary, sampler) for _, sampler in channels]
    times = np.unique(np.concatenate(keys))
    claimed = len(times) * n * 12
    if claimed > 2 * len(binary):
        raise InvalidInput(f"{path}: field 'animations[0]': {len(times)} key times of {n} "
                           f"vertices would need {claimed} bytes of frames, more than twice the "
                           f"binary chunk ({len(binary)} bytes): not one morph target per frame")
    frames = np.empty((len(times), n, 3))
    shown = np.zeros(len(times), dtype=bool)
    for (node, sampler), key_times in zip(channels, keys):
        todo = ~shown & _visible(document, binary, node, times)
        if not todo.any():
            continue
        mesh = document.get("nodes", node, "mesh", kind=int)
        where = f"{path}: field 'nodes[{node}].mesh'"
        base, mesh_faces, count = _primitive_mesh(document, binary, mesh)
        if count != n or not np.array_equal(mesh_faces, faces):
            raise InvalidInput(f"{where}: mesh {mesh} is animated but its connectivity differs "
                               "from mesh 0's: not one animated mesh")
        targets = _targets(document, binary, mesh, n)
        weights = _weights(document, binary, sampler, len(key_times), len(targets))
        blend = _interpolation_matrix(document, sampler, key_times, times[todo])
        played = (blend @ weights) @ targets.reshape(len(targets), -1)
        with np.errstate(invalid="ignore"):
            frames[todo] = (base + _translation(document, node, mesh)) + played.reshape(-1, n, 3)
        shown |= todo
    if not shown.all():
        first = int(np.argmin(shown))
        raise InvalidInput(f"{path}: field 'animations[0]': at key time {times[first]:g} s no "
                           "mesh with animated weights is visible")
    return frames, times


def _key_times(document: _Json, binary: bytes, sampler: int) -> np.ndarray:
    """(keys,) float64 sampler input times, finite and increasing."""
    index = document.get("animations", 0, "samplers", sampler, "input", kind=int)
    with np.errstate(invalid="ignore"):  # a damaged file's signalling NaNs are refused below
        values = _accessor(document, binary, index, "SCALAR", (_FLOAT,)).astype(np.float64)
    where = f"{document.path}: field 'accessors[{index}]'"
    if len(values) == 0 or first_nonfinite(values) is not None or np.any(np.diff(values) <= 0):
        raise InvalidInput(f"{where}': animation key times must be finite and increasing")
    return values


def _interpolation_matrix(document: _Json, sampler: int, keys: np.ndarray,
                          times: np.ndarray) -> sp.csr_matrix:
    """(len(times), len(keys)) sparse matrix blending key values into values at ``times``."""
    mode = document.get("animations", 0, "samplers", sampler, "interpolation", kind=str,
                        default="LINEAR")
    if mode not in INTERPOLATIONS:
        raise InvalidInput(f"{document.path}: field 'animations[0].samplers[{sampler}]."
                           f"interpolation' is '{mode[:20]}': only LINEAR and STEP are supported")
    last = len(keys) - 1
    before = np.clip(np.searchsorted(keys, times, side="right") - 1, 0, last)
    after = np.minimum(before + 1, last)
    span = keys[after] - keys[before]
    fraction = np.zeros(len(times))
    if mode == "LINEAR":
        inside = span > 0
        fraction[inside] = np.clip((times[inside] - keys[before][inside]) / span[inside], 0, 1)
    rows = np.repeat(np.arange(len(times)), 2)
    columns = np.stack([before, after], axis=1).ravel()
    values = np.stack([1 - fraction, fraction], axis=1).ravel()
    return sp.csr_matrix((values, (rows, columns)), shape=(len(times), len(keys)))


def _weights(document: _Json, binary: bytes, sampler: int, keys: int, targets: int) -> sp.csr_matrix:
    """(keys, targets) sparse morph weights of a sampler's output (dense or sparse accessor)."""
    index = document.get("animations", 0, "samplers", sampler, "output", kind=int)
    where = f"{document.path}: field 'accessors[{index}]"
    accessor = document.get("accessors", index, kind=dict)
    count = document.get("accessors", index, "count", kind=int)
    if count != keys * targets:
        raise InvalidInput(f"{where}.count' is {count}, expected {keys} keys x {targets} "
                           "morph targets")
    if "sparse" not in accessor:
        dense = _accessor(document, binary, index, "SCALAR", (_FLOAT,))
        return sp.csr_matrix(dense.astype(np.float64).reshape(keys, targets))
    if document.get("accessors", index, "componentType", kind=int) != _FLOAT or \
            document.get("accessors", index, "type", kind=str) != "SCALAR":
        raise InvalidInput(f"{where}': morph weights must be FLOAT SCALAR")
    entries = document.get("accessors", index, "sparse", "count", kind=int)
    positions = _view_values(document, binary, ("accessors", index, "sparse", "indices"), entries,
                             (5121, 5123, _UINT))
    values = _view_values(document, binary, ("accessors", index, "sparse", "values"), entries,
                          (_FLOAT,), _FLOAT).astype(np.float64)
    positions = positions.astype(np.int64)
    if entries and (positions.max() >= count or np.any(np.diff(positions) <= 0)):
        raise InvalidInput(f"{where}.sparse.indices': must increase and stay below {count}")
    if first_nonfinite(values) is not None:
        raise InvalidInput(f"{where}.sparse.values': NaN or Inf morph weights")
    matrix = sp.csr_matrix((values, (positions // targets, positions % targets)),
                           shape=(keys, targets))
    if "bufferView" in accessor:
        dense = _accessor(document, binary, index, "SCALAR", (_FLOAT,), allow_sparse=True)
        base = sp.csr_matrix(dense.astype(np.float64).reshape(keys, targets))
        replaced = sp.csr_matrix((np.ones(len(positions)), (positions // targets,
                                                            positions % targets)),
                                 shape=(keys, targets))
        matrix = base - base.multiply(replaced) + matrix
    return matrix


def _view_values(document: _Json, binary: bytes, keys: tuple, count: int,
                 component_types: tuple[int, ...], component: int | None = None) -> np.ndarray:
    """(count,) values of a sparse accessor's ``indices`` or ``values`` (tightly packed)."""
    where = f"{document.path}: field '{document.name(keys)}"
    if component is None:
        component = document.get(*keys, "componentType", kind=int)
        if component not in component_types:
            raise InvalidInput(f"{where}.componentType' is {component}, expected one of "
                               f"{', '.join(map(str, component_types))}")
    view = document.get(*keys, "bufferView", kind=int)
    view_offset = document.get("bufferViews", view, "byteOffset", kind=int, default=0)
    view_length = document.get("bufferViews", view, "byteLength", kind=int)
    start = view_offset + document.get(*keys, "byteOffset", kind=int, default=0)
    dtype = np.dtype("<" + _COMPONENT_TYPES[component])
    end = start + count * dtype.itemsize
    if end > min(view_offset + view_length, len(binary)):
        raise InvalidInput(f"{where}': bytes {start}..{end} lie outside its bufferView or the "
                           f"binary chunk ({len(binary)} bytes)")
    return np.frombuffer(binary, dtype=dtype, count=count, offset=start)


def _visible(document: _Json, binary: bytes, node: int, times: np.ndarray) -> np.ndarray:
    """(k,) bool: the node's scale (animated, else static) has no zero component at ``times``."""
    channels = document.get("animations", 0, "channels", kind=list)
    for c in range(len(channels)):
        target = ("animations", 0, "channels", c, "target")
        if document.get(*target, "path", kind=str) != "scale" or \
                document.get(*target, "node", kind=int, default=-1) != node:
            continue
        sampler = document.get("animations", 0, "channels", c, "sampler", kind=int)
        keys = _key_times(document, binary, sampler)
        index = document.get("animations", 0, "samplers", sampler, "output", kind=int)
        scales = _accessor(document, binary, index, "VEC3", (_FLOAT,), count=len(keys))
        blend = _interpolation_matrix(document, sampler, keys, times)
        with np.errstate(invalid="ignore"):
            return np.all(blend @ scales.astype(np.float64) != 0, axis=1)
    scale = _node_vector(document, node, "scale", np.ones(3))
    return np.full(len(times), bool(np.all(scale != 0)))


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
    count: int | None = None, allow_sparse: bool = False,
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
    allow_sparse : read the dense part of a sparse accessor (its substitutions are not applied)
    allow_sparse : read the dense part of a sparse accessor (its substitutions are not applied)

    Raises
    ------
    InvalidInput
        naming the accessor field that is missing, mistyped or points outside the binary chunk.
    """
    path = document.path
    where = f"{path}: field 'accessors[{index}]"
    accessor = document.get("accessors", index, kind=dict)
    if document.get("accessors", index, "type", kind=str) != kind or (
            "sparse" in accessor and not allow_sparse):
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


def _translation(document: _Json, node: int | None = None, mesh: int = 0) -> np.ndarray:
    """The (3,) ``translation`` of ``node`` (default: the first node showing ``mesh``), else zeros."""
    if node is None:
        nodes = document.document.get("nodes")
        showing = [i for i, item in enumerate(nodes if isinstance(nodes, list) else [])
                   if isinstance(item, dict) and item.get("mesh") == mesh]
        if not showing:
            return np.zeros(3)
        node = showing[0]
    return _node_vector(document, node, "translation", np.zeros(3))


def _node_vector(document: _Json, node: int, field: str, default: np.ndarray) -> np.ndarray:
    """A node's 3-vector field (``translation``, ``scale``) as float64, ``default`` when absent."""
    if field not in document.get("nodes", node, kind=dict):
        return default
    value = document.get("nodes", node, field, kind=list)
    if len(value) != 3 or not all(isinstance(v, (int, float)) and not isinstance(v, bool)
                                  and np.isfinite(v) for v in value):
        raise InvalidInput(f"{document.path}: field 'nodes[{node}].{field}' is "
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
