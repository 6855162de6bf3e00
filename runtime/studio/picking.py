"""Turning pointer input into faces and vertices: rays, the brush, rectangles, the camera.

Everything here is plain numpy over ``(n, 3)`` vertices and ``(m, 3)``
faces; nothing knows about the browser. A :class:`View` is a pinhole camera
in the frame viser reports (OpenCV's: x right, y down, z forward) with
screen positions in [0, 1] from the upper-left corner, as viser's pointer
events give them.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

# Flip from the camera's OpenCV frame (y down, z forward) to the frame the pose
# node takes for a view (y up, z towards the viewer).
OPENCV_TO_VIEW = np.diag([1.0, -1.0, -1.0])


@dataclass(frozen=True)
class Hit:
    """Where a ray first meets a mesh: the face, the point and the distance along the ray."""

    face: int
    point: np.ndarray
    distance: float


def pick_face(vertices: np.ndarray, faces: np.ndarray, origin: Sequence[float],
              direction: Sequence[float]) -> Hit | None:
    """The nearest face a ray hits (both sides count), or None; Moller-Trumbore on all faces.

    Parameters
    ----------
    vertices : (n, 3) float array
    faces : (m, 3) int array
    origin, direction : the ray; the direction need not be unit length
    """
    origin = np.asarray(origin, dtype=np.float64)
    direction = np.asarray(direction, dtype=np.float64)
    if origin.shape != (3,) or direction.shape != (3,):
        return None
    norm = np.linalg.norm(direction)
    if not (np.isfinite(origin).all() and np.isfinite(direction).all()) or norm == 0:
        return None
    direction = direction / norm
    v0, v1, v2 = (vertices[faces[:, i]] for i in range(3))
    edge1, edge2 = v1 - v0, v2 - v0
    p = np.cross(direction, edge2)
    det = np.einsum("ij,ij->i", edge1, p)
    # Degenerate faces and faces edge-on to the ray have det ~ 0; they cannot be hit.
    usable = np.abs(det) > 1e-12
    inv = np.divide(1.0, det, out=np.zeros_like(det), where=usable)
    s = origin - v0
    u = np.einsum("ij,ij->i", s, p) * inv
    q = np.cross(s, edge1)
    v = (q @ direction) * inv
    t = np.einsum("ij,ij->i", edge2, q) * inv
    hit = usable & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 0)
    if not hit.any():
        return None
    candidates = np.flatnonzero(hit)
    face = int(candidates[np.argmin(t[candidates])])
    return Hit(face, origin + t[face] * direction, float(t[face]))


def nearest_corner(vertices: np.ndarray, faces: np.ndarray, hit: Hit) -> int:
    """The vertex of the hit face nearest the hit point: what a click on a mesh marks."""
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
    for origin, direction in rays:
        hit = pick_face(vertices, faces, origin, direction)
        if hit is None:
            previous = None
            continue
        joined = previous is not None and np.linalg.norm(hit.point - previous) < JOIN_RADII * radius
        start = previous if joined else hit.point
        covered += [swept_faces(vertices, faces, start, hit.point, radius), [hit.face]]
        previous = hit.point
    return np.unique(np.concatenate(covered)).astype(np.int64)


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


def rectangle_faces(vertices: np.ndarray, faces: np.ndarray, view: View,
                    corner_a: Sequence[float], corner_b: Sequence[float]) -> np.ndarray:
    """The faces a screen rectangle selects: front-facing, centroid inside the rectangle.

    A face is taken when its centroid is in front of the camera, projects
    inside the rectangle (edges included) and its normal (by its winding,
    counter-clockwise outward) points towards the camera. Faces hidden
    behind nearer ones are not excluded: there is no depth test, so a
    rectangle over the near leg also takes the far leg's faces that look
    the same way.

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
    screen, depth = view.project(centroids)
    inside = np.all((screen >= low) & (screen <= high), axis=1)
    return np.flatnonzero(facing & inside & (depth > 0)).astype(np.int64)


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
