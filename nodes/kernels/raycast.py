"""Ray casting through open3d's RaycastingScene (Embree, on the CPU).

One :class:`Scene` holds one mesh's triangles in Embree's bounding volume
hierarchy. open3d 0.20 has no call that moves the vertices of a scene, so an
animation builds one scene a frame; for the monster (6,000 triangles) that
costs a fraction of a millisecond, far less than casting the picture's rays.

Embree works in float32. A scene therefore stores the mesh about the centre
of its bounding box, divided by the box's diagonal, and maps rays and hit
distances to and from that frame: a mesh in millimetres, or a million units
from the origin, is cast as precisely as one of unit size. Who needs exact
float64 hit points (the studio's picking) recomputes them from the hit
face, which Embree decides exactly up to float32 round-off at shared edges.

open3d is imported here, lazily: importing it costs about 0.7 s, which
commands that draw no picture should not pay. Its Linux build links the
system's libusb-1.0, which minimal images (Debian's slim, most CI machines)
lack; the ``libusb-package`` wheel carries a copy, loaded first where the
system has none, so that a plain ``pip install`` is enough, without root.
"""

from __future__ import annotations

import ctypes
import functools
import sys
from dataclasses import dataclass

import numpy as np

from animsynth.nodes.kernels.errors import InvalidInput

MISS = -1  # face id of a ray that hits nothing


def open3d_module():
    """The open3d module (imported on first use: it takes ~0.7 s).

    Raises
    ------
    InvalidInput
        open3d is missing or cannot load its system libraries, saying what to install.
    """
    _load_libusb()
    try:
        import open3d
    except (ImportError, OSError) as error:
        raise InvalidInput(
            f"open3d, which draws the pictures and picks faces, cannot be loaded ({error}); "
            "pip install libusb-package open3d, or on Debian or Ubuntu: apt-get install -y "
            "libusb-1.0-0") from None
    return open3d


@functools.cache  # once a process: open3d_module runs for every scene and cast
def _load_libusb() -> None:
    """Load libusb-1.0 for open3d: the system's, else libusb-package's copy.

    A library loaded with RTLD_GLOBAL satisfies the same soname (libusb-1.0.so.0)
    when open3d's own library is loaded next.
    """
    if not sys.platform.startswith("linux"):
        return
    try:
        ctypes.CDLL("libusb-1.0.so.0", mode=ctypes.RTLD_GLOBAL)
        return
    except OSError:
        pass
    try:
        import libusb_package
    except ImportError:
        return  # open3d's import then fails, and the message says what to install
    path = libusb_package.get_library_path()
    if path is not None:
        ctypes.CDLL(str(path), mode=ctypes.RTLD_GLOBAL)


@dataclass(frozen=True)
class Hits:
    """Where rays first meet a mesh.

    Attributes
    ----------
    face : (p,) int64 array, the face hit, MISS (-1) where the ray hits nothing
    uv : (p, 2) float32 array, barycentric weights of the face's second and third
        corner at the hit point (the first corner's is 1 - u - v)
    distance : (p,) float64 array, along the unit ray direction in the mesh's
        units; inf where the ray misses
    """

    face: np.ndarray
    uv: np.ndarray
    distance: np.ndarray

    @property
    def hit(self) -> np.ndarray:
        """(p,) bool array: the rays that hit a face."""
        return self.face != MISS


class Scene:
    """A triangle mesh ready for ray casting.

    Parameters
    ----------
    positions : (n, 3) float array, finite
    faces : (m, 3) int array
    threads : int, Embree's threads for building and casting; 0 lets it choose

    Attributes
    ----------
    centre : (3,) float64 array and scale : float, the frame the triangles are
        stored in: stored = (world - centre) / scale
    """

    def __init__(self, positions: np.ndarray, faces: np.ndarray, threads: int = 0) -> None:
        o3d = open3d_module()
        positions = np.asarray(positions, dtype=np.float64)
        faces = np.asarray(faces)
        used = np.zeros(len(positions), dtype=bool)
        used[faces.ravel()] = True  # a mask, not np.unique: no sort of 3m ids every frame
        used = positions[used] if faces.size else positions[:1]
        low, high = used.min(axis=0), used.max(axis=0)
        self.centre = (low + high) / 2
        self.scale = float(np.linalg.norm(high - low)) or 1.0
        self.threads = threads
        self.n_faces = len(faces)
        stored = ((positions - self.centre) / self.scale).astype(np.float32)
        self._scene = o3d.t.geometry.RaycastingScene(nthreads=threads)
        if len(faces):
            self._scene.add_triangles(o3d.core.Tensor(stored),
                                      o3d.core.Tensor(faces.astype(np.uint32)))

    def _rays(self, origins: np.ndarray, directions: np.ndarray, unit: bool = False,
              ) -> tuple[object, np.ndarray]:
        """Rays in the stored frame as an open3d tensor, and the directions' lengths
        (ones when the caller says they are ``unit`` already)."""
        rays = np.empty((len(directions), 6), dtype=np.float32)
        origins = (np.asarray(origins, dtype=np.float64) - self.centre) / self.scale
        # Column by column: numpy is several times slower on rows of three.
        for k in range(3):
            rays[:, k] = origins[..., k]
        if unit:
            for k in range(3):
                rays[:, 3 + k] = directions[:, k]
            return open3d_module().core.Tensor.from_numpy(rays), np.ones(len(directions))
        directions = np.asarray(directions, dtype=np.float64)
        length = np.sqrt(np.einsum("pj,pj->p", directions, directions))
        safe = np.where(length > 0, length, 1.0)
        for k in range(3):
            rays[:, 3 + k] = directions[:, k] / safe
        return open3d_module().core.Tensor.from_numpy(rays), length

    def cast(self, origins: np.ndarray, directions: np.ndarray, unit: bool = False) -> Hits:
        """The first face every ray meets, from either side.

        Parameters
        ----------
        origins : (p, 3) or (3,) float array, in the mesh's units
        directions : (p, 3) float array, any length; zero rows miss
        unit : bool, the directions are unit vectors already (saves normalizing them)

        Returns
        -------
        Hits of p rays
        """
        directions = np.asarray(directions).reshape(-1, 3)
        if self.n_faces == 0 or len(directions) == 0:
            p = len(directions)
            return Hits(np.full(p, MISS, np.int64), np.zeros((p, 2), np.float32),
                        np.full(p, np.inf))
        rays, length = self._rays(origins, directions, unit)
        out = self._scene.cast_rays(rays, nthreads=self.threads)
        face = out["primitive_ids"].numpy().astype(np.int64)
        hit = (face != self._scene.INVALID_ID) & (length > 0)
        face[~hit] = MISS
        distance = np.where(hit, out["t_hit"].numpy() * self.scale, np.inf)
        return Hits(face, out["primitive_uvs"].numpy(), distance)

    def occluded(self, origins: np.ndarray, directions: np.ndarray, near: float, far: float,
                 ) -> np.ndarray:
        """Whether each ray meets any face between ``near`` and ``far`` along it.

        Parameters
        ----------
        origins, directions : (p, 3) float arrays, directions of any non-zero length
        near, far : float, distances along the unit direction, in the mesh's units

        Returns
        -------
        (p,) bool array
        """
        if self.n_faces == 0 or len(directions) == 0:
            return np.zeros(len(directions), dtype=bool)
        rays, _ = self._rays(origins, directions)
        hit = self._scene.test_occlusions(rays, tnear=near / self.scale, tfar=far / self.scale,
                                          nthreads=self.threads)
        return hit.numpy().astype(bool)

    def all_hits(self, origins: np.ndarray, directions: np.ndarray,
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Every face each ray meets, not only the first.

        Parameters
        ----------
        origins, directions : (p, 3) float arrays, directions of any non-zero length

        Returns
        -------
        ray : (h,) int64 array, the ray of each hit
        face : (h,) int64 array, the face it meets
        distance : (h,) float64 array, along the unit direction in the mesh's units
        """
        if self.n_faces == 0 or len(directions) == 0:
            empty = np.zeros(0, dtype=np.int64)
            return empty, empty, np.zeros(0)
        rays, _ = self._rays(origins, directions)
        out = self._scene.list_intersections(rays, nthreads=self.threads)
        return (out["ray_ids"].numpy().astype(np.int64),
                out["primitive_ids"].numpy().astype(np.int64),
                out["t_hit"].numpy().astype(np.float64) * self.scale)


def hit_points(positions: np.ndarray, faces: np.ndarray, face: np.ndarray, uv: np.ndarray,
               ) -> np.ndarray:
    """World positions of hits from their faces and barycentric coordinates.

    Parameters
    ----------
    positions : (n, 3) float array
    faces : (m, 3) int array
    face : (p,) int array of hit faces (no misses)
    uv : (p, 2) float array, see :class:`Hits`

    Returns
    -------
    (p, 3) float64 array
    """
    corners = positions[faces[face]]  # (p, 3, 3)
    weights = np.column_stack([1 - uv[:, 0] - uv[:, 1], uv])
    return np.einsum("pc,pcj->pj", weights, corners)
