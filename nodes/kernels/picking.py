"""Turning pointer input into faces and vertices: rays, the brush, rectangles.

Everything here works on ``(n, 3)`` vertices and ``(m, 3)`` faces and knows
nothing of a browser: a ray is an (origin, direction) pair in the mesh's
units, a screen position is in pixels of a :class:`~.camera.Camera`'s
picture (x to the right, y downwards, as :func:`~.camera.project` gives
them).

Rays go through open3d's RaycastingScene (Embree), the renderer's
:class:`~.raycast.Scene`: the first face a ray meets is exact, at
silhouettes too, and a rectangle's occlusion test is one ray from the eye to
each candidate face's centroid. Scenes are kept for the few meshes last
picked on (a click, a stroke and a rectangle on one mesh build one scene),
keyed by a hash of the mesh's arrays so that an edited mesh gets a new one.

The brush is the scribble node's own rule (:mod:`.scribble`): a dab takes
the faces whose centroid lies within its radius, as a sphere in a graph
file does, and a stroke the faces near the path swept between dabs.
"""

from __future__ import annotations

import hashlib
import threading
from collections import OrderedDict
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from animsynth.nodes.kernels.camera import Camera, project
from animsynth.nodes.kernels.mesh import face_centroids, face_cross_products
from animsynth.nodes.kernels.raycast import Scene
from animsynth.nodes.kernels.scribble import faces_in_spheres, faces_near_polyline

Ray = tuple[Sequence[float], Sequence[float]]
"""An (origin, direction) pair, each of three numbers; the direction need not be unit."""


@dataclass(frozen=True)
class Hit:
    """Where a ray first meets a mesh.

    Attributes
    ----------
    face : int, the face hit
    point : (3,) float64 array, the hit point
    distance : float, along the unit ray direction, in the mesh's units
    """

    face: int
    point: np.ndarray
    distance: float


SCENES_KEPT = 4
_scenes: OrderedDict[bytes, Scene] = OrderedDict()
_scenes_lock = threading.Lock()


def scene_of(vertices: np.ndarray, faces: np.ndarray) -> Scene:
    """The ray-casting scene of a mesh, built once and kept for the last few meshes.

    Parameters
    ----------
    vertices : (n, 3) float array
    faces : (m, 3) int array

    Returns
    -------
    Scene, ready to cast from any thread (its hierarchy is built here, under a lock)
    """
    vertices = np.ascontiguousarray(vertices, dtype=np.float64)
    faces = np.ascontiguousarray(faces, dtype=np.int64)
    digest = hashlib.blake2b(digest_size=16)
    for array in (vertices, faces):
        digest.update(np.array(array.shape, dtype=np.int64).tobytes())
        digest.update(array.tobytes())
    key = digest.digest()
    with _scenes_lock:
        scene = _scenes.get(key)
        if scene is None:
            scene = Scene(vertices, faces)
            # Embree builds its hierarchy on the first query; do it now, not in two threads.
            scene.cast(np.zeros(3), np.array([[0.0, 0.0, 1.0]]))
            _scenes[key] = scene
            while len(_scenes) > SCENES_KEPT:
                _scenes.popitem(last=False)
        _scenes.move_to_end(key)
    return scene


def usable_rays(rays: Sequence[Ray]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rays as arrays, with unit directions, and which of them can be cast.

    Parameters
    ----------
    rays : p (origin, direction) pairs

    Returns
    -------
    origins, directions : (p, 3) float64 arrays; directions unit where usable
    usable : (p,) bool array, False for a ray of another shape, with a NaN or
        infinity, or of zero direction
    """
    origins = np.full((len(rays), 3), np.nan)
    directions = np.full((len(rays), 3), np.nan)
    for i, (origin, direction) in enumerate(rays):
        origin, direction = np.asarray(origin, np.float64), np.asarray(direction, np.float64)
        if origin.shape == direction.shape == (3,):
            origins[i], directions[i] = origin, direction
    norm = np.linalg.norm(directions, axis=1)
    usable = np.isfinite(origins).all(axis=1) & np.isfinite(norm) & (norm > 0)
    directions[usable] /= norm[usable, None]
    return origins, directions, usable


def exact_distances(vertices: np.ndarray, faces: np.ndarray, origins: np.ndarray,
                    directions: np.ndarray, face: np.ndarray, distance: np.ndarray) -> np.ndarray:
    """Distances along unit rays to the planes of the faces they hit, in float64.

    Embree decides which face a ray meets; where it meets it is recomputed
    here from that face's plane, so hit points are exact to float64 whatever
    the mesh's units. Faces seen edge-on keep Embree's distance.

    Parameters
    ----------
    vertices : (n, 3) float array
    faces : (m, 3) int array
    origins, directions : (p, 3) float arrays, unit directions
    face : (p,) int array, the faces hit
    distance : (p,) float array, Embree's distances (float32 precision)

    Returns
    -------
    (p,) float64 array
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    corner = vertices[faces[face, 0]]
    normal = face_cross_products(vertices, faces[face])
    across = np.einsum("pj,pj->p", normal, directions)
    usable = np.abs(across) > 1e-9 * np.linalg.norm(normal, axis=1)
    exact = np.einsum("pj,pj->p", normal, corner - origins) / np.where(usable, across, 1.0)
    return np.where(usable, exact, distance)


def pick_faces(vertices: np.ndarray, faces: np.ndarray, rays: Sequence[Ray]) -> list[Hit | None]:
    """The nearest face each ray hits (both sides count), cast in one batch.

    Parameters
    ----------
    vertices : (n, 3) float array
    faces : (m, 3) int array
    rays : p (origin, direction) pairs; directions need not be unit length

    Returns
    -------
    list of p Hit or None (a ray that misses, or is malformed: see :func:`usable_rays`)
    """
    origins, directions, usable = usable_rays(rays)
    hits: list[Hit | None] = [None] * len(rays)
    kept = np.flatnonzero(usable)
    if len(kept) == 0 or len(faces) == 0:
        return hits
    found = scene_of(vertices, faces).cast(origins[kept], directions[kept], unit=True)
    met = np.flatnonzero(found.hit)
    ray = kept[met]
    distance = exact_distances(vertices, np.asarray(faces), origins[ray], directions[ray],
                               found.face[met], found.distance[met])
    points = origins[ray] + distance[:, None] * directions[ray]
    for i, face, point, t in zip(ray, found.face[met], points, distance):
        hits[i] = Hit(int(face), point, float(t))
    return hits


def pick_face(vertices: np.ndarray, faces: np.ndarray, origin: Sequence[float],
              direction: Sequence[float]) -> Hit | None:
    """The nearest face one ray hits (both sides count), or None.

    Parameters
    ----------
    vertices : (n, 3) float array
    faces : (m, 3) int array
    origin, direction : (3,) the ray; the direction need not be unit length

    Returns
    -------
    Hit or None
    """
    return pick_faces(vertices, faces, [(origin, direction)])[0]


def nearest_corner(vertices: np.ndarray, faces: np.ndarray, hit: Hit) -> int:
    """The vertex of the hit face nearest the hit point: what a click on a mesh marks.

    Parameters
    ----------
    vertices : (n, 3) float array
    faces : (m, 3) int array
    hit : where a ray met the mesh (:func:`pick_face`)

    Returns
    -------
    int, a vertex id
    """
    corners = faces[hit.face]
    return int(corners[np.argmin(np.linalg.norm(vertices[corners] - hit.point, axis=1))])


def brush_faces(vertices: np.ndarray, faces: np.ndarray, center: Sequence[float],
                radius: float) -> np.ndarray:
    """Ids of the faces whose centroid is within ``radius`` of ``center``: one brush dab.

    This is the scribble node's rule for spheres, so a dab selects what a
    sphere of the same size in the graph file would.

    Parameters
    ----------
    vertices : (n, 3) float array
    faces : (m, 3) int array
    center : (3,) point
    radius : float

    Returns
    -------
    (k,) int64 array, sorted face ids
    """
    inside = faces_in_spheres(face_centroids(vertices, faces),
                              np.asarray(center, dtype=np.float64)[None], np.array([radius]))
    return np.flatnonzero(inside).astype(np.int64)


# Consecutive dabs of a stroke closer than this many brush radii are joined by
# the brush swept between them: a quick drag reports positions far apart. Farther
# jumps are left apart, since they more likely cross empty space (between two
# legs) where a straight sweep would paint what lies behind.
JOIN_RADII = 6.0


def stroke_faces(vertices: np.ndarray, faces: np.ndarray, rays: Sequence[Ray],
                 radius: float) -> np.ndarray:
    """The faces a brush stroke covers: a dab of ``radius`` where each ray hits,
    consecutive dabs less than :data:`JOIN_RADII` radii apart joined by the
    brush swept between them (the scribble node's rule for strokes).

    Each dab also takes the face it hit, so that a brush smaller than the
    faces still marks something. Rays that miss add nothing (and break the
    sweep).

    Parameters
    ----------
    vertices : (n, 3) float array
    faces : (m, 3) int array
    rays : (origin, direction) pairs, one per pointer position of the stroke
    radius : float, the brush radius in mesh units

    Returns
    -------
    (k,) int64 array, sorted face ids (empty when every ray missed)
    """
    centroids = face_centroids(vertices, faces)
    covered = np.zeros(len(faces), dtype=bool)
    previous = None
    for hit in pick_faces(vertices, faces, rays):
        if hit is None:
            previous = None
            continue
        joined = previous is not None and np.linalg.norm(hit.point - previous) < JOIN_RADII * radius
        covered |= faces_near_polyline(centroids, [previous if joined else hit.point, hit.point],
                                       radius)
        covered[hit.face] = True
        previous = hit.point
    return np.flatnonzero(covered).astype(np.int64)


# A face counts as seen when the ray to its centroid meets nothing nearer than this
# fraction of the mesh's size before it: float32 round-off, not a nearer surface.
SEEN_TOLERANCE = 1e-5


def unoccluded(vertices: np.ndarray, faces: np.ndarray, camera: Camera,
               facing: np.ndarray) -> np.ndarray:
    """Which of the ``facing`` faces are not hidden behind other faces.

    One ray from the eye to each face's centroid: the face is seen when the
    first face the ray meets is itself, or one no nearer than the centroid
    (up to float32 round-off). Exact, at silhouettes too; every face of the
    mesh can hide another.

    Parameters
    ----------
    vertices : (n, 3) float array
    faces : (m, 3) int array
    camera : Camera, the eye
    facing : (m,) bool array, the faces to test (those that look at the camera)

    Returns
    -------
    (m,) bool array, False for faces not tested and for faces behind the camera
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    _, depth = project(camera, vertices)
    tested = np.flatnonzero(np.asarray(facing, dtype=bool) & np.all(depth[faces] > 0, axis=1))
    seen = np.zeros(len(faces), dtype=bool)
    if len(tested) == 0:
        return seen
    scene = scene_of(vertices, faces)
    towards = face_centroids(vertices, faces[tested]) - camera.eye
    distance = np.linalg.norm(towards, axis=1)
    hits = scene.cast(camera.eye, towards)
    seen[tested] = (hits.face == tested) | (
        hits.distance >= distance - SEEN_TOLERANCE * scene.scale)
    return seen


def rectangle_faces(vertices: np.ndarray, faces: np.ndarray, camera: Camera,
                    corner_a: Sequence[float], corner_b: Sequence[float]) -> np.ndarray:
    """The faces a screen rectangle selects: seen from the camera, centroid inside the rectangle.

    A face is taken when its centroid projects inside the rectangle (edges
    included), its normal (by its winding, counter-clockwise outward)
    points towards the camera and it is not hidden behind nearer faces
    (:func:`unoccluded`), so that a rectangle over the near leg leaves the
    far leg alone.

    Parameters
    ----------
    vertices : (n, 3) float array
    faces : (m, 3) int array
    camera : Camera, the one the rectangle was drawn through
    corner_a, corner_b : (2,) opposite corners in the camera's pixels, in either order

    Returns
    -------
    (k,) int64 array, sorted face ids
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    low, high = np.minimum(corner_a, corner_b), np.maximum(corner_a, corner_b)
    centroids = face_centroids(vertices, faces)
    towards_eye = camera.eye - centroids
    facing = np.einsum("ij,ij->i", face_cross_products(vertices, faces), towards_eye) > 0
    pixels, _ = project(camera, centroids)
    inside = np.all((pixels >= low) & (pixels <= high), axis=1)
    return np.flatnonzero(unoccluded(vertices, faces, camera, facing & inside)).astype(np.int64)


def screen_turn(centre: Sequence[float], start: Sequence[float], end: Sequence[float]) -> float:
    """Degrees the pointer sweeps about a screen point going from ``start`` to ``end``,
    counter-clockwise as the viewer sees it (the pose node's sense for a view axis).

    Parameters
    ----------
    centre, start, end : (2,) screen positions in pixels, y downwards (square
        pixels, so that angles are true on screen)

    Returns
    -------
    float in [-180, 180)

    Examples
    --------
    >>> screen_turn((50, 50), (60, 50), (50, 40))  # right to up: a quarter turn
    90.0
    """
    centre, ends = np.asarray(centre, np.float64), np.asarray([start, end], np.float64)
    # Screen y grows downwards; up is positive for a counter-clockwise angle.
    heading = np.arctan2(centre[1] - ends[:, 1], ends[:, 0] - centre[0])
    turn = np.degrees(heading[1] - heading[0])
    return float((turn + 180.0) % 360.0 - 180.0)
