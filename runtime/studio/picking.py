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
    # Degenerate faces and faces edge-on to the ray have det ~ 0 relative to their edges'
    # size (whatever the mesh's units); they cannot be hit.
    scale = np.linalg.norm(edge1, axis=1) * np.linalg.norm(edge2, axis=1)
    usable = np.abs(det) > 1e-12 * scale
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


# Cells of the depth test: the median face's size on screen, but no smaller than
# this fraction of the canvas height, and no more cells than this in all (a
# canvas of any shape: the aspect comes from the browser).
SMALLEST_DEPTH_CELL = 1 / 1024
MOST_DEPTH_CELLS = 1 << 22
# Where a face writes its depth: the barycentric lattice of thirds (corners, edge
# thirds, centroid), so that a face up to about three cells wide leaves no hole.
_LATTICE = np.array([(i, j, 3 - i - j) for i in range(4) for j in range(4 - i)]) / 3.0


def unoccluded(vertices: np.ndarray, faces: np.ndarray, view: View,
               facing: np.ndarray) -> np.ndarray:
    """Which faces are not hidden behind nearer faces, by a coarse depth buffer.

    The canvas is cut into square cells about the size of the median face
    on screen; every face that looks at the camera writes its nearest depth
    into the cells under a lattice of its points (corners, edge thirds,
    centroid), and a face counts as
    seen when its centroid is no farther behind the nearest depth written
    in its centroid's cell than its own plane explains (its depth extent,
    plus its depth's rate of change on screen times the reach of a
    neighbour in that cell). Approximate where faces are more than about
    three cells wide (holes between their lattice points) and at
    silhouettes (a cell there holds near and far).

    Parameters
    ----------
    vertices : (n, 3) float array
    faces : (m, 3) int array
    view : the camera
    facing : (m,) bool array, faces that look at the camera (the only occluders)

    Returns
    -------
    (m,) bool array
    """
    screen, depth = view.project(vertices)
    corners_screen, corners_depth = screen[faces], depth[faces]  # (m, 3, 2), (m, 3)
    centroid_screen, centroid_depth = view.project(vertices[faces].mean(axis=1))
    in_front = facing & np.all(corners_depth > 0, axis=1)
    if not in_front.any():
        return np.zeros(len(faces), dtype=bool)
    # Screen x is scaled by the aspect so that cells are square on the canvas.
    scale = np.array([view.aspect, 1.0])
    extent = np.ptp(corners_screen[in_front] * scale, axis=1).max(axis=1)
    cell = max(float(np.median(extent)), SMALLEST_DEPTH_CELL,
               np.sqrt(max(view.aspect, 1.0) / MOST_DEPTH_CELLS))
    columns = int(np.ceil(view.aspect / cell)) + 1

    rows = int(np.ceil(1.0 / cell)) + 1
    off_canvas = columns * rows  # one more cell, written by points off the canvas, read by none

    def cells(points: np.ndarray) -> np.ndarray:
        ij = np.floor(np.clip(points, 0.0, 1.0) * scale / cell).astype(np.int64)
        on_canvas = np.all((points >= 0.0) & (points <= 1.0), axis=-1)
        return np.where(on_canvas, ij[..., 1] * columns + ij[..., 0], off_canvas)

    writers = np.flatnonzero(in_front)
    written = cells(np.einsum("pc,wcx->wpx", _LATTICE, corners_screen[writers]))
    nearest = np.full(off_canvas + 1, np.inf)
    np.minimum.at(nearest, written.ravel(),
                  np.repeat(corners_depth[writers].min(axis=1), len(_LATTICE)))
    # On one surface, depth changes across the canvas at the rate of the face's own
    # plane; nearer depths written in the same cell by neighbours are excused up to
    # that rate times the distance a neighbour's corner can be (two cells and a face).
    corners = corners_screen * scale
    edges, rises = corners[:, 1:] - corners[:, :1], corners_depth[:, 1:] - corners_depth[:, :1]
    det = edges[:, 0, 0] * edges[:, 1, 1] - edges[:, 0, 1] * edges[:, 1, 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        slope_x = (rises[:, 0] * edges[:, 1, 1] - rises[:, 1] * edges[:, 0, 1]) / det
        slope_y = (rises[:, 1] * edges[:, 0, 0] - rises[:, 0] * edges[:, 1, 0]) / det
    rate = np.where(np.abs(det) > 1e-15, np.hypot(slope_x, slope_y), np.inf)
    reach = 2 * cell + np.ptp(corners, axis=1).max(axis=1)
    with np.errstate(invalid="ignore"):  # an edge-on face (infinite rate) is always excused
        slack = np.ptp(corners_depth, axis=1) + np.nan_to_num(rate * reach, nan=np.inf)
    seen = centroid_depth <= nearest[cells(centroid_screen)] + slack
    return in_front & seen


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
    return np.flatnonzero(inside & unoccluded(vertices, faces, view, facing)).astype(np.int64)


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
