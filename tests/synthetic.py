"""Generated meshes and animations whose answers are known by construction.

- :func:`bending_tube`: a closed capped cylinder along x that bends at a joint
  at x = 0: the left half stays put, the right half rotates about the z axis
  through the joint, and a short band around the joint blends the two with a
  smoothstep. Rigid halves and a known joint are what the indicator,
  partition, scribble and blend tests assert against.
- :func:`face_like`: a deformed icosphere (a head-ish blob with a nose) with
  two regional "expressions" (a mouth pull and a brow raise), each moving
  only vertices near its own centre: the geodesic-blend case of the paper's
  Fig. 11.

Everything is deterministic (no random numbers).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from animsynth.nodes.kernels.mesh import Animation, Mesh, edge_face_incidence


@dataclass(frozen=True)
class Tube:
    """The bending tube and where its parts are.

    Attributes
    ----------
    animation : Animation, k frames of the bend
    left : (m,) bool array, faces whose vertices all stay rigid with the left half
    right : (m,) bool array, faces whose vertices all rotate rigidly with the right half
    band : (m,) bool array, the remaining faces, across the smooth joint
    """

    animation: Animation
    left: np.ndarray
    right: np.ndarray
    band: np.ndarray


@dataclass(frozen=True)
class FaceLike:
    """The face-like mesh and its two expressions.

    Attributes
    ----------
    mesh : Mesh, the neutral face
    mouth : Animation, moves vertices near ``mouth_center`` only
    brow : Animation, moves vertices near ``brow_center`` only
    mouth_center, brow_center : (3,) float arrays, on the surface
    """

    mesh: Mesh
    mouth: Animation
    brow: Animation
    mouth_center: np.ndarray
    brow_center: np.ndarray


def capped_tube(
    length: float = 4.0, radius: float = 0.5, n_along: int = 40, n_around: int = 24
) -> Mesh:
    """A closed, manifold, outward-oriented capped cylinder along x, centred at 0.

    Parameters
    ----------
    length, radius : float
    n_along : int, number of segments along x (rings = n_along + 1)
    n_around : int, vertices per ring

    Returns
    -------
    Mesh with (n_along + 1) * n_around + 2 vertices (the two cap centres last)
    and 2 * n_around * (n_along + 1) faces.
    """
    x = np.linspace(-length / 2, length / 2, n_along + 1)
    phi = 2 * np.pi * np.arange(n_around) / n_around
    ring_x, ring_phi = np.meshgrid(x, phi, indexing="ij")
    rings = np.stack(
        [ring_x, radius * np.cos(ring_phi), radius * np.sin(ring_phi)], axis=-1
    ).reshape(-1, 3)
    caps = np.array([[-length / 2, 0.0, 0.0], [length / 2, 0.0, 0.0]])
    vertices = np.concatenate([rings, caps])

    ring = np.arange(n_along)[:, None]
    j = np.arange(n_around)[None, :]
    a = ring * n_around + j
    b = ring * n_around + (j + 1) % n_around
    c, d = a + n_around, b + n_around
    side = np.concatenate(
        [np.stack([a, b, c], -1).reshape(-1, 3), np.stack([b, d, c], -1).reshape(-1, 3)]
    )
    first = np.arange(n_around)
    last = n_along * n_around + first
    left_center, right_center = len(rings), len(rings) + 1
    left_cap = np.stack(
        [np.full(n_around, left_center), (first + 1) % n_around, first], axis=1
    )
    right_cap = np.stack(
        [np.full(n_around, right_center), last, n_along * n_around + (first + 1) % n_around],
        axis=1,
    )
    return Mesh(vertices, np.concatenate([side, left_cap, right_cap]))


def smoothstep(t: np.ndarray) -> np.ndarray:
    """C1 ramp from 0 (t <= 0) to 1 (t >= 1).

    Parameters
    ----------
    t : (...) float array

    Returns
    -------
    (...) float array
    """
    t = np.clip(t, 0.0, 1.0)
    return t * t * (3 - 2 * t)


def bending_tube(
    n_frames: int = 6,
    max_angle: float = np.pi / 2,
    band: float = 0.6,
    length: float = 4.0,
    radius: float = 0.5,
    n_along: int = 40,
    n_around: int = 24,
) -> Tube:
    """The tube of :func:`capped_tube`, bending at x = 0 over ``n_frames`` frames.

    Frame f rotates the right half by ``max_angle * (f + 1) / n_frames`` about
    the z axis through the origin; a vertex at x in the band |x| < band / 2
    rotates by the angle times smoothstep((x + band / 2) / band).

    Parameters
    ----------
    n_frames : int
    max_angle : float, radians, the last frame's bend
    band : float, width of the smooth joint along x
    length, radius, n_along, n_around : see :func:`capped_tube`

    Returns
    -------
    Tube
    """
    mesh = capped_tube(length, radius, n_along, n_around)
    x, y, z = mesh.vertices.T
    ramp = smoothstep((x + band / 2) / band)
    angles = max_angle * (np.arange(1, n_frames + 1) / n_frames)[:, None] * ramp[None, :]
    cos, sin = np.cos(angles), np.sin(angles)
    frames = np.stack([x * cos - y * sin, x * sin + y * cos, np.broadcast_to(z, cos.shape)], -1)
    face_ramp = ramp[mesh.faces]
    left = (face_ramp == 0).all(axis=1)
    right = (face_ramp == 1).all(axis=1)
    return Tube(Animation(mesh, frames), left, right, ~(left | right))


def icosphere(subdivisions: int) -> Mesh:
    """Unit icosphere, outward oriented.

    Parameters
    ----------
    subdivisions : int, each splits every face into four

    Returns
    -------
    Mesh with 20 * 4**subdivisions faces.
    """
    g = (1 + np.sqrt(5)) / 2
    vertices = np.array(
        [[-1, g, 0], [1, g, 0], [-1, -g, 0], [1, -g, 0],
         [0, -1, g], [0, 1, g], [0, -1, -g], [0, 1, -g],
         [g, 0, -1], [g, 0, 1], [-g, 0, -1], [-g, 0, 1]], dtype=float,
    )
    faces = np.array(
        [[0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11],
         [1, 5, 9], [5, 11, 4], [11, 10, 2], [10, 7, 6], [7, 1, 8],
         [3, 9, 4], [3, 4, 2], [3, 2, 6], [3, 6, 8], [3, 8, 9],
         [4, 9, 5], [2, 4, 11], [6, 2, 10], [8, 6, 7], [9, 8, 1]],
    )
    for _ in range(subdivisions):
        edges, edge_of, _ = edge_face_incidence(faces)
        mid = len(vertices) + edge_of.reshape(-1, 3)
        vertices = np.concatenate([vertices, vertices[edges].mean(axis=1)])
        # half-edge k of a face runs from corner k to k+1, so mid[:, k] sits between them
        faces = np.concatenate([
            np.stack([faces[:, 0], mid[:, 0], mid[:, 2]], 1),
            np.stack([faces[:, 1], mid[:, 1], mid[:, 0]], 1),
            np.stack([faces[:, 2], mid[:, 2], mid[:, 1]], 1),
            mid,
        ])
    return Mesh(vertices / np.linalg.norm(vertices, axis=1, keepdims=True), faces)


def regional_expression(
    vertices: np.ndarray, center: np.ndarray, radius: float, lift: np.ndarray, n_frames: int
) -> np.ndarray:
    """Frames where vertices near ``center`` move by ``lift`` with a Gaussian falloff.

    The amplitude rises and falls as sin(pi t) over the frames; vertices
    farther than ``radius`` from the centre do not move at all.

    Parameters
    ----------
    vertices : (n, 3) float array
    center : (3,) float array
    radius : float, support of the falloff
    lift : (3,) float array, displacement at the centre at full amplitude
    n_frames : int

    Returns
    -------
    (n_frames, n, 3) float array
    """
    distance = np.linalg.norm(vertices - center, axis=1)
    falloff = np.exp(-4 * (distance / radius) ** 2) * (distance < radius)
    amplitude = np.sin(np.pi * np.arange(1, n_frames + 1) / (n_frames + 1))
    return vertices + amplitude[:, None, None] * falloff[None, :, None] * lift


def face_like(subdivisions: int = 4, n_frames: int = 5) -> FaceLike:
    """A head-like blob (stretched icosphere with a nose) with two expressions.

    The face looks along +x; the mouth is low on the front, the brow high.

    Parameters
    ----------
    subdivisions : int, icosphere level (4 gives 5,120 faces)
    n_frames : int, frames per expression

    Returns
    -------
    FaceLike
    """
    sphere = icosphere(subdivisions)
    v = sphere.vertices * np.array([0.9, 0.8, 1.1])
    nose_direction = np.array([1.0, 0.0, 0.0])
    bump = np.exp(-20 * np.sum((sphere.vertices - nose_direction) ** 2, axis=1))
    v = v + 0.25 * bump[:, None] * nose_direction
    mesh = Mesh(v, sphere.faces)

    def surface_point(direction: np.ndarray) -> np.ndarray:
        return v[np.argmax(sphere.vertices @ (direction / np.linalg.norm(direction)))]

    mouth_center = surface_point(np.array([1.0, 0.0, -0.6]))
    brow_center = surface_point(np.array([1.0, 0.0, 0.6]))
    mouth = regional_expression(v, mouth_center, 0.45, np.array([0.0, 0.0, 0.12]), n_frames)
    brow = regional_expression(v, brow_center, 0.45, np.array([0.05, 0.0, 0.12]), n_frames)
    return FaceLike(mesh, Animation(mesh, mouth), Animation(mesh, brow), mouth_center, brow_center)
