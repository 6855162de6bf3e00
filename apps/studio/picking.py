"""Turning pointer input into faces and vertices: rays, the brush, rectangles, the camera.

Everything here works on ``(n, 3)`` vertices and ``(m, 3)`` faces; nothing
knows about the browser. A :class:`View` is a pinhole camera in the frame
viser reports (OpenCV's: x right, y down, z forward) with screen positions
in [0, 1] from the upper-left corner, as viser's pointer events give them.

Rays go through open3d's RaycastingScene (Embree), the renderer's
:class:`~animsynth.nodes.kernels.raycast.Scene`: the first face a ray meets
is exact, at silhouettes too, and a rectangle's occlusion test is one ray
from the eye to each candidate face's centroid. Scenes are kept for the few
meshes last picked on (a click, a stroke and a rectangle on one mesh build
one scene), keyed by a hash of the mesh's arrays so that an edited mesh
gets a new one.
"""

from __future__ import annotations

import hashlib
import threading
from collections import OrderedDict
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from animsynth.nodes.kernels.raycast import Scene

# Flip from the camera's OpenCV frame (y down, z forward) to the frame the pose
# node takes for a view (y up, z towards the viewer).
OPENCV_TO_VIEW = np.diag([1.0, -1.0, -1.0])


@dataclass(frozen=True)
class Hit:
    """Where a ray first meets a mesh: the face, the point and the distance along the ray."""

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


def _usable_ray(origin: Sequence[float], direction: Sequence[float],
                ) -> tuple[np.ndarray, np.ndarray] | None:
    """The ray as (3,) float arrays with a unit direction, or None when it is malformed."""
    origin = np.asarray(origin, dtype=np.float64)
    direction = np.asarray(direction, dtype=np.float64)
    if origin.shape != (3,) or direction.shape != (3,):
        return None
    norm = np.linalg.norm(direction)
    if not (np.isfinite(origin).all() and np.isfinite(direction).all()) or norm == 0:
        return None
    return origin, direction / norm


def _exact_hits(vertices: np.ndarray, faces: np.ndarray, origins: np.ndarray,
                directions: np.ndarray, face: np.ndarray, distance: np.ndarray) -> np.ndarray:
    """Distances along unit rays to the planes of the faces Embree found, in float64.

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
    a, b, c = (vertices[faces[face, i]] for i in range(3))
    normal = np.cross(b - a, c - a)
    across = np.einsum("pj,pj->p", normal, directions)
    scale = np.linalg.norm(normal, axis=1)
    usable = np.abs(across) > 1e-9 * scale
    exact = np.einsum("pj,pj->p", normal, a - origins) / np.where(usable, across, 1.0)
    return np.where(usable, exact, distance)


def pick_face(vertices: np.ndarray, faces: np.ndarray, origin: Sequence[float],
              direction: Sequence[float]) -> Hit | None:
    """The nearest face a ray hits (both sides count), or None.

    Parameters
    ----------
    vertices : (n, 3) float array
    faces : (m, 3) int array
    origin, direction : the ray; the direction need not be unit length
    """
    ray = _usable_ray(origin, direction)
    if ray is None or len(faces) == 0:
        return None
    origin, direction = ray
    hits = scene_of(vertices, faces).cast(origin, direction[None])
    if not hits.hit[0]:
        return None
    face = int(hits.face[0])
    t = float(_exact_hits(np.asarray(vertices, np.float64), np.asarray(faces), origin[None],
                          direction[None], hits.face, hits.distance)[0])
    return Hit(face, origin + t * direction, t)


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


def face_centroids(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(m, 3) centroid of every face."""
    return vertices[faces].mean(axis=1)


def brush_faces(vertices: np.ndarray, faces: np.ndarray, center: Sequence[float],
                radius: float) -> np.ndarray:
    """Ids of the faces whose centroid is within ``radius`` of ``center``.

    This is the scribble node's own rule for spheres, so a brush dab selects
    what a sphere of the same size in the graph file would.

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
    return swept_faces(vertices, faces, center, center, radius)


# Consecutive dabs of a stroke closer than this many brush radii are joined by
# the brush swept between them: a quick drag reports positions far apart. Farther
# jumps are left apart, since they more likely cross empty space (between two
# legs) where a straight sweep would paint what lies behind.
JOIN_RADII = 6.0


def swept_faces(vertices: np.ndarray, faces: np.ndarray, start: Sequence[float],
                end: Sequence[float], radius: float) -> np.ndarray:
    """Ids of the faces whose centroid is within ``radius`` of the segment from
    ``start`` to ``end``: a brush of that radius swept along it.

    Parameters
    ----------
    vertices : (n, 3) float array
    faces : (m, 3) int array
    start, end : (3,) points
    radius : float

    Returns
    -------
    (k,) int64 array, sorted face ids
    """
    start, end = np.asarray(start, dtype=np.float64), np.asarray(end, dtype=np.float64)
    offsets = face_centroids(vertices, faces) - start
    segment = end - start
    length2 = float(segment @ segment)
    along = np.clip(offsets @ segment / length2, 0.0, 1.0) if length2 > 0 else 0.0
    apart = offsets - np.multiply.outer(along, segment)
    return np.flatnonzero(np.einsum("ij,ij->i", apart, apart) <= radius * radius)


def stroke_faces(vertices: np.ndarray, faces: np.ndarray,
                 rays: Sequence[tuple[Sequence[float], Sequence[float]]], radius: float) -> np.ndarray:
    """The faces a brush stroke covers: a dab of ``radius`` where each ray hits,
    consecutive dabs less than :data:`JOIN_RADII` radii apart joined by the
    brush swept between them.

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
    covered = [np.zeros(0, dtype=np.int64)]
    previous = None
    for hit in pick_faces(vertices, faces, rays):
        if hit is None:
            previous = None
            continue
        joined = previous is not None and np.linalg.norm(hit.point - previous) < JOIN_RADII * radius
        start = previous if joined else hit.point
        covered += [swept_faces(vertices, faces, start, hit.point, radius), [hit.face]]
        previous = hit.point
    return np.unique(np.concatenate(covered)).astype(np.int64)


def pick_faces(vertices: np.ndarray, faces: np.ndarray,
               rays: Sequence[tuple[Sequence[float], Sequence[float]]]) -> list[Hit | None]:
    """:func:`pick_face` for many rays, cast in one batch.

    Parameters
    ----------
    vertices : (n, 3) float array
    faces : (m, 3) int array
    rays : (origin, direction) pairs

    Returns
    -------
    list of Hit or None, one per ray
    """
    usable = [_usable_ray(origin, direction) for origin, direction in rays]
    kept = [i for i, ray in enumerate(usable) if ray is not None]
    hits: list[Hit | None] = [None] * len(usable)
    if not kept or len(faces) == 0:
        return hits
    origins = np.array([usable[i][0] for i in kept])
    directions = np.array([usable[i][1] for i in kept])
    found = scene_of(vertices, faces).cast(origins, directions)
    met = np.flatnonzero(found.hit)
    t = _exact_hits(np.asarray(vertices, np.float64), np.asarray(faces), origins[met],
                    directions[met], found.face[met], found.distance[met])
    for j, distance in zip(met, t):
        hits[kept[j]] = Hit(int(found.face[j]), origins[j] + distance * directions[j],
                            float(distance))
    return hits


def quaternion_matrix(wxyz: Sequence[float]) -> np.ndarray:
    """The (3, 3) rotation of a quaternion w-x-y-z (normalized first)."""
    w, x, y, z = np.asarray(wxyz, dtype=np.float64) / np.linalg.norm(wxyz)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


@dataclass(frozen=True)
class View:
    """A pinhole camera: where it is, how it is turned, how wide it sees.

    Attributes
    ----------
    position : (3,) float array, the eye in world coordinates
    rotation : (3, 3) float array, camera-to-world; its columns are the
        camera's x (right), y (down) and z (forward) axes, OpenCV's frame
    fov : float, vertical field of view in radians
    aspect : float, width over height of the canvas
    """

    position: np.ndarray
    rotation: np.ndarray
    fov: float
    aspect: float

    def project(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Screen positions and depths of world points.

        Parameters
        ----------
        points : (k, 3) float array

        Returns
        -------
        screen : (k, 2) float array, [0, 1] across the canvas from its upper-left corner
        depth : (k,) float array, distance in front of the camera (<= 0 behind it)
        """
        local = (np.asarray(points, dtype=np.float64) - self.position) @ self.rotation
        depth = local[:, 2]
        half_height = np.tan(self.fov / 2)
        safe = np.where(depth > 0, depth, 1.0)  # points behind the camera are dropped by depth
        screen = np.column_stack([0.5 + local[:, 0] / safe / (2 * half_height * self.aspect),
                                  0.5 + local[:, 1] / safe / (2 * half_height)])
        return screen, depth

    def ray(self, screen: Sequence[float]) -> tuple[np.ndarray, np.ndarray]:
        """The ray (origin, unit direction) through a screen position in [0, 1]^2."""
        u, v = (float(c) for c in screen)
        half_height = np.tan(self.fov / 2)
        local = np.array([(2 * u - 1) * half_height * self.aspect, (2 * v - 1) * half_height, 1.0])
        direction = self.rotation @ local
        return self.position.copy(), direction / np.linalg.norm(direction)

    def pose_view(self) -> np.ndarray:
        """(3, 3) view-to-world rotation as the pose node takes it: x right, y up, z to the viewer."""
        return self.rotation @ OPENCV_TO_VIEW


# A face counts as seen when the ray to its centroid meets nothing nearer than this
# fraction of the mesh's size before it: float32 round-off, not a nearer surface.
SEEN_TOLERANCE = 1e-5


def unoccluded(vertices: np.ndarray, faces: np.ndarray, view: View,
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
    view : the camera
    facing : (m,) bool array, the faces to test (those that look at the camera)

    Returns
    -------
    (m,) bool array, False for faces not tested and for faces behind the camera
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    _, depth = view.project(vertices)
    tested = np.flatnonzero(np.asarray(facing, dtype=bool) & np.all(depth[faces] > 0, axis=1))
    seen = np.zeros(len(faces), dtype=bool)
    if len(tested) == 0:
        return seen
    scene = scene_of(vertices, faces)
    towards = vertices[faces[tested]].mean(axis=1) - view.position
    distance = np.linalg.norm(towards, axis=1)
    hits = scene.cast(view.position, towards)
    seen[tested] = (hits.face == tested) | (
        hits.distance >= distance - SEEN_TOLERANCE * scene.scale)
    return seen


def rectangle_faces(vertices: np.ndarray, faces: np.ndarray, view: View,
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
    view : the camera the rectangle was drawn through
    corner_a, corner_b : opposite corners, screen positions in [0, 1]^2

    Returns
    -------
    (k,) int64 array, sorted face ids
    """
    low = np.minimum(corner_a, corner_b)
    high = np.maximum(corner_a, corner_b)
    triangles = vertices[faces]
    centroids = triangles.mean(axis=1)
    normals = np.cross(triangles[:, 1] - triangles[:, 0], triangles[:, 2] - triangles[:, 0])
    facing = np.einsum("ij,ij->i", normals, view.position - centroids) > 0
    screen, _ = view.project(centroids)
    inside = np.all((screen >= low) & (screen <= high), axis=1)
    return np.flatnonzero(unoccluded(vertices, faces, view, facing & inside)).astype(np.int64)


def screen_turn(centre: Sequence[float], start: Sequence[float], end: Sequence[float],
                aspect: float) -> float:
    """Degrees the pointer sweeps about a screen point going from ``start`` to ``end``,
    counter-clockwise as the viewer sees it (the pose node's sense for a view axis).

    Parameters
    ----------
    centre, start, end : screen positions in [0, 1]^2 from the upper-left corner
    aspect : float, width over height of the canvas (so that angles are true on screen)

    Returns
    -------
    float in [-180, 180)
    """
    def heading(point: Sequence[float]) -> float:
        # Screen y grows downwards; up is positive for a counter-clockwise angle.
        return float(np.arctan2(centre[1] - point[1], (point[0] - centre[0]) * aspect))

    turn = np.degrees(heading(end) - heading(start))
    return float((turn + 180.0) % 360.0 - 180.0)
