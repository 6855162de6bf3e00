"""Pixar USD (.usd, .usda, .usdc): an animation as a mesh with time-sampled points.

Layout written by :func:`write_usd_animation` (and, without time samples, by
:func:`write_usd_mesh`)::

    #usda 1.0
    (   defaultPrim = "animsynth"
        upAxis = "Y"   metersPerUnit = 1
        timeCodesPerSecond = fps   framesPerSecond = fps
        startTimeCode = 0   endTimeCode = k - 1 )
    def Xform "animsynth" (kind = "component")
        def Mesh "mesh"
            faceVertexCounts = [3, 3, ...]   faceVertexIndices = faces, 0-based
            subdivisionScheme = "none"       orientation = rightHanded (the default)
            points = reference;  points.timeSamples = {i: frame i}
            normals (vertex interpolation) = unit area-weighted normals, per time code
            extent = bounding box, per time code

Frame i is at time code i, so a player shows it at ``i / fps`` seconds. Points,
normals and extents are float (``point3f[]``), the only precision UsdGeom
meshes have; a mesh far from the origin (see :mod:`.common`) is stored around
its bounding-box center, which is then the Xform's double-precision
``xformOp:translate``. ``.usd`` and ``.usdc`` are written in the binary crate
format, ``.usda`` as text. No axis conversion: coordinates are written as given
and the stage declares ``upAxis = "Y"``, which is the convention of our other
formats; ``metersPerUnit`` says what one unit is (default 1: meters).

:func:`read_usd` reads the first ``Mesh`` prim of any USD stage (in stage
traversal order): frames are the time samples of ``points`` in time-code
order (the default value alone, as one frame, when there are none), the
reference is the default value of ``points`` (else the first sample),
polygons are fan-triangulated as by the OBJ and PLY readers (``leftHanded``
meshes get their winding reversed), and the vertex order is the file's. The
prim's local-to-world transform at the default time is applied to every
frame (time-varying transforms are not); up axis and units are not
converted.

``pxr`` is imported when a USD file is read or written; it comes with
Pixar's ``usd-core`` wheel (``pip install usd-core``).
"""

from __future__ import annotations

import os
import types
from pathlib import Path

import numpy as np

from animsynth.nodes.formats.atomic import staging_folder
from animsynth.nodes.formats.common import (
    FLOAT32_TOLERANCE,
    PathLike,
    check_animation_to_write,
    check_mesh_to_write,
    check_regular_file,
    first_nonfinite,
    float32_error,
    frame_rate,
    frame_vertex_normals,
    mesh_size,
    warn_float32_only,
)
from animsynth.nodes.formats.polygons import fan_triangulate
from animsynth.nodes.kernels.errors import InvalidInput
from animsynth.nodes.kernels.mesh import Animation, Mesh, check_mesh

USD_SUFFIXES = (".usd", ".usda", ".usdc")
ROOT = "/animsynth"
MESH = "/animsynth/mesh"


def _pxr(path: PathLike) -> types.SimpleNamespace:
    """The pxr modules this format needs, or an error saying how to install them."""
    try:
        from pxr import Gf, Kind, Sdf, Tf, Usd, UsdGeom, Vt
    except ImportError:
        raise InvalidInput(
            f"{path}: reading and writing USD files needs Pixar's USD Python modules (pxr), "
            "which are not installed: pip install usd-core (or pip install 'animsynth[usd]')"
        ) from None
    return types.SimpleNamespace(Gf=Gf, Kind=Kind, Sdf=Sdf, Tf=Tf, Usd=Usd, UsdGeom=UsdGeom, Vt=Vt)


def write_usd_animation(path: PathLike, animation: Animation, meters_per_unit: float = 1.0) -> None:
    """Write an animation as a USD mesh whose points are sampled at time codes 0 .. k - 1.

    Parameters
    ----------
    path : the .usd, .usda or .usdc file, replaced atomically
    animation : Animation with a (n, 3) reference, (m, 3) faces and (k, n, 3) frames
    meters_per_unit : float > 0, the stage's ``metersPerUnit`` (1: the mesh is in meters)

    Also writes per time code the (n, 3) unit vertex normals and the (2, 3)
    extent of the frame. A mesh far from the origin is stored around its
    center (see the module docstring); frames still too far for float32 give a
    :class:`~.common.PrecisionWarning`.

    Raises
    ------
    InvalidInput
        pxr is missing, an unknown extension, an unusable reference, non-finite
        frames or a bad ``meters_per_unit``; nothing is written.
    """
    check_animation_to_write(path, animation)
    reference = animation.reference
    offset = _offset(reference.vertices, mesh_size(reference))
    frames = animation.frames - offset
    error = float32_error(frames)
    if error > FLOAT32_TOLERANCE * mesh_size(reference):
        warn_float32_only(path, error, mesh_size(reference))
    normals = frame_vertex_normals(animation.frames, reference.faces)
    _write(path, reference, offset, frames, normals, animation.fps, meters_per_unit)


def write_usd_mesh(path: PathLike, mesh: Mesh, meters_per_unit: float = 1.0) -> None:
    """Write a mesh as a USD file with one ``Mesh`` prim and no time samples.

    Parameters
    ----------
    path : the .usd, .usda or .usdc file, replaced atomically
    mesh : Mesh with (n, 3) vertices and (m, 3) faces
    meters_per_unit : float > 0, the stage's ``metersPerUnit``

    Raises
    ------
    InvalidInput
        pxr is missing, an unknown extension or an unusable mesh; nothing is written.
    """
    check_mesh_to_write(path, mesh)
    offset = _offset(mesh.vertices, mesh_size(mesh))
    _write(path, mesh, offset, None, frame_vertex_normals(mesh.vertices, mesh.faces), None,
           meters_per_unit)


def _offset(vertices: np.ndarray, size: float) -> np.ndarray:
    """(3,) center stored as a double translation when float32 cannot hold ``vertices``."""
    if float32_error(vertices) <= FLOAT32_TOLERANCE * size:
        return np.zeros(3)
    return (vertices.min(axis=0) + vertices.max(axis=0)) / 2


def _write(
    path: PathLike,
    mesh: Mesh,
    offset: np.ndarray,
    frames: np.ndarray | None,
    normals: np.ndarray,
    fps: float | None,
    meters_per_unit: float,
) -> None:
    """Author the stage in a staging folder beside ``path``, then rename it into place.

    Parameters
    ----------
    frames : (k, n, 3) positions minus ``offset``, or None for a mesh
    normals : (k, n, 3) per frame, or (n, 3) for a mesh
    fps : frames per second, None for a mesh
    """
    suffix = Path(path).suffix.lower()
    if suffix not in USD_SUFFIXES:
        raise InvalidInput(f"{path}: not written: a USD file ends in {', '.join(USD_SUFFIXES)}")
    if not (np.isfinite(meters_per_unit) and meters_per_unit > 0):
        raise InvalidInput(f"{path}: not written: meters_per_unit is {meters_per_unit}, expected > 0")
    pxr = _pxr(path)
    vec3 = pxr.Vt.Vec3fArray.FromNumpy
    destination = Path(path)
    with staging_folder(destination.parent) as staging:
        staged = staging / destination.name
        stage = pxr.Usd.Stage.CreateNew(str(staged))
        pxr.UsdGeom.SetStageUpAxis(stage, pxr.UsdGeom.Tokens.y)
        pxr.UsdGeom.SetStageMetersPerUnit(stage, float(meters_per_unit))
        root = pxr.UsdGeom.Xform.Define(stage, ROOT)
        stage.SetDefaultPrim(root.GetPrim())
        pxr.Usd.ModelAPI(root.GetPrim()).SetKind(pxr.Kind.Tokens.component)
        if offset.any():
            root.AddTranslateOp(pxr.UsdGeom.XformOp.PrecisionDouble).Set(pxr.Gf.Vec3d(*offset.tolist()))
        usd_mesh = pxr.UsdGeom.Mesh.Define(stage, MESH)
        usd_mesh.CreateSubdivisionSchemeAttr(pxr.UsdGeom.Tokens.none)
        usd_mesh.CreateFaceVertexCountsAttr(pxr.Vt.IntArray.FromNumpy(
            np.full(mesh.n_faces, 3, dtype=np.int32)))
        usd_mesh.CreateFaceVertexIndicesAttr(pxr.Vt.IntArray.FromNumpy(
            mesh.faces.astype(np.int32).ravel()))
        base = (mesh.vertices - offset).astype(np.float32)
        points = usd_mesh.CreatePointsAttr(vec3(base))
        normal_attr = usd_mesh.CreateNormalsAttr()
        usd_mesh.SetNormalsInterpolation(pxr.UsdGeom.Tokens.vertex)
        extent = usd_mesh.CreateExtentAttr(vec3(_extent(base)))
        if frames is None:
            normal_attr.Set(vec3(normals.astype(np.float32)))
        else:
            k = len(frames)
            stage.SetTimeCodesPerSecond(float(fps))
            stage.SetFramesPerSecond(float(fps))
            stage.SetStartTimeCode(0.0)
            stage.SetEndTimeCode(float(k - 1))
            positions = frames.astype(np.float32)
            normals = normals.astype(np.float32)
            lows, highs = positions.min(axis=1), positions.max(axis=1)
            for i in range(k):  # one call per time sample; each is a whole-array copy
                time = pxr.Usd.TimeCode(float(i))
                points.Set(vec3(positions[i]), time)
                normal_attr.Set(vec3(normals[i]), time)
                extent.Set(vec3(np.stack([lows[i], highs[i]])), time)
        stage.GetRootLayer().Save()
        del stage
        os.replace(staged, destination)


def _extent(points: np.ndarray) -> np.ndarray:
    """(2, 3) float32 bounding box (min, max) of (n, 3) points."""
    return np.stack([points.min(axis=0), points.max(axis=0)]).astype(np.float32)


def read_usd(path: PathLike, fps: float | None = None) -> Animation:
    """Read the first mesh of a USD stage and the time samples of its points.

    Parameters
    ----------
    path : a .usd, .usda or .usdc file
    fps : float, optional; overrides the rate implied by the time codes and
        the stage's ``timeCodesPerSecond``

    Returns
    -------
    Animation with (n, 3) reference, (m, 3) fan-triangulated faces and
    (k, n, 3) frames, one per time sample of ``points`` (one frame when
    ``points`` has no time samples), in float64 after the prim's transform.

    Raises
    ------
    InvalidInput
        pxr is missing; the file is missing, not USD, or has no Mesh prim; the
        mesh has no points or faces, polygons with fewer than 3 corners, a
        point count that changes over time, out-of-range indices or NaN/Inf
        points; naming the file and the prim or time code.
    """
    pxr = _pxr(path)
    stage = _open(pxr, path)
    prim = next((p for p in stage.Traverse() if p.IsA(pxr.UsdGeom.Mesh)), None)
    if prim is None:
        raise InvalidInput(f"{path}: no Mesh prim in the stage: nothing to read as an animation")
    where = f"{path}: prim {prim.GetPath()}"
    usd_mesh = pxr.UsdGeom.Mesh(prim)
    faces = _faces(pxr, usd_mesh, where)
    points = usd_mesh.GetPointsAttr()
    times = list(points.GetTimeSamples())
    default = points.Get(pxr.Usd.TimeCode.Default())
    if default is None and not times:
        raise InvalidInput(f"{where}: attribute 'points' has no value")
    samples = [_array(points.Get(pxr.Usd.TimeCode(t)), f"{where}.points at time code {t:g}")
               for t in times]
    reference = samples[0] if default is None else _array(default, f"{where}.points")
    frames = np.stack(samples) if samples else reference[None]
    wrong = [t for t, s in zip(times, samples) if s.shape != reference.shape]
    if wrong:
        raise InvalidInput(f"{where}: attribute 'points' has {len(samples[times.index(wrong[0])])} "
                           f"points at time code {wrong[0]:g} but {len(reference)} by default: "
                           "a changing point count is not an animation of one mesh")
    matrix = np.array(pxr.UsdGeom.Xformable(prim).ComputeLocalToWorldTransform(
        pxr.Usd.TimeCode.Default()), dtype=np.float64)
    reference = reference @ matrix[:3, :3] + matrix[3, :3]
    frames = frames @ matrix[:3, :3] + matrix[3, :3]
    check_mesh(reference, faces, name=where)
    bad = first_nonfinite(frames)
    if bad is not None:
        raise InvalidInput(f"{where}: attribute 'points' at time code {times[bad[0]]:g}: point "
                           f"{bad[1]} is NaN or Inf")
    if fps is None:
        rate = stage.GetTimeCodesPerSecond()
        fps = frame_rate(np.array(times) / rate, f"{where}.points time samples") \
            if len(times) >= 2 else float(rate)
    return Animation(Mesh(reference, faces), frames, fps)


def read_usd_mesh(path: PathLike) -> Mesh:
    """The reference mesh of :func:`read_usd` (the default value of the first Mesh's points)."""
    return read_usd(path).reference


def _open(pxr: types.SimpleNamespace, path: PathLike):
    """The stage of ``path``, opened afresh (not from pxr's layer registry)."""
    try:
        check_regular_file(path)
    except FileNotFoundError:
        raise InvalidInput(f"{path}: no such file") from None
    except OSError as error:
        raise InvalidInput(f"{path}: cannot read ({error.strerror})") from None
    if Path(path).is_dir():
        raise InvalidInput(f"{path}: is a folder, expected a USD file")
    try:
        layer = pxr.Sdf.Layer.OpenAsAnonymous(str(path))
        stage = pxr.Usd.Stage.Open(layer) if layer is not None else None
    except pxr.Tf.ErrorException as error:
        message = str(error).strip().splitlines()[-1][:160] if str(error).strip() else ""
        raise InvalidInput(f"{path}: not a readable USD file ({message})") from None
    if stage is None:
        raise InvalidInput(f"{path}: not a readable USD file")
    return stage


def _faces(pxr: types.SimpleNamespace, usd_mesh, where: str) -> np.ndarray:
    """(m, 3) int64 triangles of a UsdGeom.Mesh, fan-triangulated, counter-clockwise."""
    values = []
    for name, attribute in (("faceVertexCounts", usd_mesh.GetFaceVertexCountsAttr()),
                            ("faceVertexIndices", usd_mesh.GetFaceVertexIndicesAttr())):
        value = attribute.Get(pxr.Usd.TimeCode.Default())
        if value is None:
            value = attribute.Get(pxr.Usd.TimeCode.EarliestTime())
        if value is None or len(value) == 0:
            raise InvalidInput(f"{where}: attribute '{name}' is empty: the mesh has no faces")
        values.append(np.array(value, dtype=np.int64))
    counts, indices = values
    if counts.min() < 3:
        face = int(np.argmin(counts))
        raise InvalidInput(f"{where}: face {face} has {counts[face]} corners, needs at least 3")
    if counts.sum() != len(indices):
        raise InvalidInput(f"{where}: faceVertexCounts add up to {counts.sum()} corners but "
                           f"faceVertexIndices has {len(indices)}")
    faces = fan_triangulate(indices, counts)
    if usd_mesh.GetOrientationAttr().Get() == pxr.UsdGeom.Tokens.leftHanded:
        faces = faces[:, [0, 2, 1]]
    return faces


def _array(value, where: str) -> np.ndarray:
    """A VtVec3fArray (or similar) as an (n, 3) float64 array."""
    array = np.array(value, dtype=np.float64)
    if array.ndim != 2 or array.shape[1] != 3:
        raise InvalidInput(f"{where}: expected 3D points, found an array of shape {array.shape}")
    return array
