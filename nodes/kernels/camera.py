"""A pinhole camera framed automatically on what it has to show.

The camera looks at the points from a direction given by azimuth and
elevation around the world's up axis, centred on them and just far enough
away that every point (every frame's, for an animation) falls inside the
picture, so the whole bounding box of the motion is in view. The
renderer casts its rays through the pixels as :func:`project` maps points
to them, so framing and picture agree. Everything scales with the points:
a mesh in millimetres is framed exactly like the same mesh in metres.

A camera can also be placed as an interactive viewer reports one
(:func:`camera_at`: an eye and a turn), and :func:`ray_directions` gives the
rays through picture positions, the inverse of :func:`project`, with which
the studio picks what is under the pointer.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from animsynth.nodes.kernels.errors import InvalidInput

UP_AXES = ("y", "z")
FIELD_OF_VIEW = 30.0  # vertical, degrees: mild perspective, shapes stay recognisable
MARGIN = 0.06  # fraction of the half-height kept free around the points


@dataclass(frozen=True)
class Camera:
    """Where the camera stands, what it looks at, and the picture it makes.

    Attributes
    ----------
    eye, center, up : (3,) float64 arrays; ``up`` is a unit vector orthogonal to the view
    fov : float, vertical field of view in degrees
    near, far : float, clipping distances along the view axis, 0 < near < far
    width, height : int, picture size in pixels
    """

    eye: np.ndarray
    center: np.ndarray
    up: np.ndarray
    fov: float
    near: float
    far: float
    width: int
    height: int

    def to_array(self) -> np.ndarray:
        """(12,) float64: eye, center, up, fov, near, far."""
        return np.concatenate([self.eye, self.center, self.up, [self.fov, self.near, self.far]])


def view_direction(azimuth: float, elevation: float, up_axis: str = "y") -> np.ndarray:
    """Unit vector from the looked-at point towards the camera.

    Azimuth 0 and elevation 0 look at the front: from +Z when Y is up (the
    OpenGL convention), from -Y when Z is up (Blender's front view). Positive
    azimuth turns the camera towards +X, positive elevation raises it.

    Parameters
    ----------
    azimuth, elevation : float, degrees
    up_axis : "y" or "z"

    Returns
    -------
    (3,) float64 array
    """
    if up_axis not in UP_AXES:
        raise InvalidInput(f"up axis {up_axis!r} is not one of {list(UP_AXES)}")
    a, e = np.radians(azimuth), np.radians(elevation)
    horizontal, vertical = np.cos(e), np.sin(e)
    if up_axis == "y":
        return np.array([horizontal * np.sin(a), vertical, horizontal * np.cos(a)])
    return np.array([horizontal * np.sin(a), -horizontal * np.cos(a), vertical])


def camera_basis(eye: np.ndarray, center: np.ndarray, up: np.ndarray) -> np.ndarray:
    """Right, up and back axes of a camera at ``eye`` looking at ``center``.

    Parameters
    ----------
    eye, center : (3,) float arrays
    up : (3,) float array, the world's up; need not be orthogonal to the view

    Returns
    -------
    (3, 3) float64 array whose rows are unit vectors right, up, back (towards the eye).
    """
    back = np.asarray(eye, float) - np.asarray(center, float)
    back = back / np.linalg.norm(back)
    right = np.cross(up, back)
    if np.linalg.norm(right) < 1e-9:
        # Looking straight along the up axis: any horizontal right axis will do.
        right = np.cross(np.roll(up, 1), back)
    right = right / np.linalg.norm(right)
    return np.stack([right, np.cross(back, right), back])


def frame_points(
    points: np.ndarray,
    width: int,
    height: int,
    azimuth: float = 45.0,
    elevation: float = 20.0,
    up_axis: str = "y",
    fov: float = FIELD_OF_VIEW,
) -> Camera:
    """A camera that shows every point, as large as the picture allows.

    For a point at (x, y, s) in the camera's right, up and back axes relative
    to the looked-at centre, the camera's distance D must satisfy
    D >= s + |x| / tan(horizontal half angle) and D >= s + |y| / tan(vertical
    half angle); the smallest such D, less a margin, is taken. The centre
    starts at the bounding box's centre and is moved sideways a few times so
    that the points' picture is centred too.

    Parameters
    ----------
    points : (..., 3) float array, e.g. (n, 3) vertices or (k, n, 3) frames
    width, height : int, picture size in pixels
    azimuth, elevation : float, degrees (see :func:`view_direction`)
    up_axis : "y" or "z"
    fov : float, vertical field of view in degrees

    Returns
    -------
    Camera
    """
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if len(points) == 0 or not np.isfinite(points).all():
        raise InvalidInput("nothing to frame: the points are empty or not finite")
    # Coordinate rows (3, p) throughout: numpy is many times slower on rows of three,
    # and an animation has hundreds of thousands of points.
    rows = np.ascontiguousarray(points.T)
    low, high = rows.min(axis=1), rows.max(axis=1)
    if not np.any(high > low):
        raise InvalidInput("nothing to frame: all points coincide")
    eye_direction = view_direction(azimuth, elevation, up_axis)
    axes = camera_basis(eye_direction, np.zeros(3), np.eye(3)[UP_AXES.index(up_axis) + 1])
    tan_v = np.tan(np.radians(fov) / 2) * (1 - MARGIN)
    tangents = np.array([tan_v * width / height, tan_v])
    # (3, p): right, up, back of every point about the origin. einsum, not BLAS: OpenBLAS
    # threads a product this long, and its threads stall on a busy machine.
    in_axes = np.einsum("ij,jp->ip", axes, rows)
    center = (low + high) / 2
    for _ in range(3):
        local = in_axes - (axes @ center)[:, None]
        distance = _fitting_distance(local, tangents)
        # Angular extent of the points, as tangents of the view; move its middle to the axis.
        ahead = distance - local[2]
        middle = np.array([(np.max(c / ahead) + np.min(c / ahead)) / 2 for c in local[:2]])
        center = center + distance * (middle @ axes[:2])
    local = in_axes - (axes @ center)[:, None]
    distance = _fitting_distance(local, tangents)
    depths = distance - local[2]
    return Camera(
        eye=center + distance * eye_direction,
        center=center,
        up=axes[1],
        fov=float(fov),
        near=float(depths.min()) * 0.5,
        far=float(depths.max()) * 2.0,
        width=int(width),
        height=int(height),
    )


def _fitting_distance(local: np.ndarray, tangents: np.ndarray) -> float:
    """Smallest camera distance at which points (right, up, back) fit in the view.

    Parameters
    ----------
    local : (3, p) float array, rows right, up, back of the points in camera axes
        relative to the looked-at centre
    tangents : (2,) float array, tangents of the horizontal and vertical half angles
    """
    return float(max(np.max(local[2] + np.abs(local[0]) / tangents[0]),
                     np.max(local[2] + np.abs(local[1]) / tangents[1])))


def project(camera: Camera, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pixel coordinates and depth of points seen by ``camera``.

    Pixel (0, 0) is the top-left corner of the top-left pixel; pixel centres
    are at half-integers, as in OpenGL.

    Parameters
    ----------
    camera : Camera
    points : (..., 3) float array

    Returns
    -------
    pixels : (..., 2) float64 array, x to the right and y downwards
    depth : (..., ) float64 array, distance along the view axis (positive in front)
    """
    axes = camera_basis(camera.eye, camera.center, camera.up)
    # einsum, not BLAS: OpenBLAS threads long products, and its threads stall on a busy machine.
    local = np.einsum("...j,ij->...i", np.asarray(points, dtype=np.float64) - camera.eye, axes)
    depth = -local[..., 2]
    focal = focal_length(camera)
    with np.errstate(divide="ignore", invalid="ignore"):
        x = 0.5 * camera.width + focal * local[..., 0] / depth
        y = 0.5 * camera.height - focal * local[..., 1] / depth
    return np.stack([x, y], axis=-1), depth


def focal_length(camera: Camera) -> float:
    """The camera's focal length in pixels: half the picture's height over the tangent
    of half the vertical field of view."""
    return 0.5 * camera.height / float(np.tan(np.radians(camera.fov) / 2))


def camera_at(eye: np.ndarray, rotation: np.ndarray, fov: float, width: int, height: int,
              near: float = float(np.finfo(np.float64).tiny), far: float = np.inf) -> Camera:
    """A camera at ``eye`` turned by ``rotation``, as interactive viewers (viser,
    OpenCV) report one.

    Parameters
    ----------
    eye : (3,) float array
    rotation : (3, 3) float array, camera-to-world: its columns are the camera's
        right, down and forward axes (OpenCV's camera frame)
    fov : float, vertical field of view in degrees
    width, height : int, picture (canvas) size in pixels
    near, far : float, clipping distances; by default nothing is clipped

    Returns
    -------
    Camera looking along the rotation's third column, its up the second negated

    Examples
    --------
    >>> above = camera_at(np.array([0.0, 0.0, 10.0]), np.diag([1.0, -1.0, -1.0]), 40.0, 200, 100)
    >>> pixels, depth = project(above, np.array([[0.0, 0.0, 0.0]]))
    >>> pixels.tolist(), depth.tolist()
    ([[100.0, 50.0]], [10.0])
    """
    eye = np.asarray(eye, dtype=np.float64)
    rotation = np.asarray(rotation, dtype=np.float64)
    return Camera(eye=eye, center=eye + rotation[:, 2], up=-rotation[:, 1], fov=float(fov),
                  near=float(near), far=float(far), width=int(width), height=int(height))


def ray_directions(camera: Camera, pixels: np.ndarray) -> np.ndarray:
    """Unit directions of the rays from the eye through picture positions: the
    inverse of :func:`project`.

    Parameters
    ----------
    camera : Camera
    pixels : (..., 2) float array, x to the right and y downwards, as :func:`project` gives

    Returns
    -------
    (..., 3) float64 array; the rays start at ``camera.eye``

    Examples
    --------
    >>> above = camera_at(np.array([0.0, 0.0, 10.0]), np.diag([1.0, -1.0, -1.0]), 40.0, 200, 100)
    >>> ray_directions(above, np.array([100.0, 50.0])).tolist()  # the picture's centre
    [0.0, 0.0, -1.0]
    """
    pixels = np.asarray(pixels, dtype=np.float64)
    return np.ascontiguousarray(np.moveaxis(pixel_ray_directions(camera, pixels[..., 0], pixels[..., 1]),
                                            0, -1))


def pixel_ray_directions(camera: Camera, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """:func:`ray_directions` coordinate by coordinate, for many rays: numpy is
    several times faster on three long rows than on many rows of three.

    Parameters
    ----------
    camera : Camera
    x, y : (...) float arrays, picture positions, as :func:`project` gives

    Returns
    -------
    (3, ...) float64 array of unit vectors, a row per coordinate
    """
    right, up, back = camera_basis(camera.eye, camera.center, camera.up)
    focal = focal_length(camera)
    # The ray through (x, y) is right * (x - w/2) / f + up * (h/2 - y) / f - back.
    across = (np.asarray(x, dtype=np.float64) - 0.5 * camera.width) / focal
    upward = (0.5 * camera.height - np.asarray(y, dtype=np.float64)) / focal
    directions = np.stack([right[k] * across + up[k] * upward - back[k] for k in range(3)])
    directions /= np.sqrt(directions[0] ** 2 + directions[1] ** 2 + directions[2] ** 2)
    return directions
