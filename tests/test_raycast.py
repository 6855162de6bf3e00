"""Ray casting through open3d's RaycastingScene: the renderer's scenes and the studio's picks.

The cases are built so that the answer is known: a small square in front of
a larger one hides exactly what its outline covers, so a ray a hair inside
the outline meets the front and a hair outside meets the back.
"""

from __future__ import annotations

import numpy as np
import pytest

from animsynth.nodes.kernels.camera import camera_at
from animsynth.nodes.kernels.mesh import face_centroids
from animsynth.nodes.kernels.picking import pick_face, pick_faces, rectangle_faces, stroke_faces
from animsynth.nodes.kernels.raycast import MISS, Scene, hit_points


def square(x0: float, x1: float, y0: float, y1: float, z: float) -> tuple[np.ndarray, np.ndarray]:
    """Two counter-clockwise triangles (normal +z) covering [x0, x1] x [y0, y1] at height z."""
    vertices = np.array([[x0, y0, z], [x1, y0, z], [x1, y1, z], [x0, y1, z]], float)
    return vertices, np.array([[0, 1, 2], [0, 2, 3]])


def front_and_back(edge: float = 0.5) -> tuple[np.ndarray, np.ndarray]:
    """A back square [0, 1]^2 at z = 0 (faces 0, 1) and a front one [0, edge] x [0, 1]
    at z = 1 (faces 2, 3)."""
    back, back_faces = square(0, 1, 0, 1, 0.0)
    front, front_faces = square(0, edge, 0, 1, 1.0)
    return np.vstack([back, front]), np.vstack([back_faces, front_faces + 4])


def test_hits_give_the_face_its_barycentrics_and_the_distance_in_the_meshs_units():
    for scale, offset in ((1.0, 0.0), (1e-6, 0.0), (1e6, 1e8)):
        vertices, faces = square(0, 1, 0, 1, 0.0)
        vertices = vertices * scale + offset
        origin = np.array([0.7, 0.2, 2.0]) * scale + offset
        hits = Scene(vertices, faces).cast(origin, np.array([[0.0, 0.0, -1.0], [0, 0, 1]]))
        assert hits.face[0] == 0 and hits.face[1] == MISS and hits.distance[1] == np.inf
        assert hits.distance[0] == pytest.approx(2.0 * scale, rel=1e-5)
        point = hit_points(vertices, faces, hits.face[:1], hits.uv[:1].astype(float))[0]
        np.testing.assert_allclose(point, origin + [0, 0, -2.0 * scale], atol=1e-5 * scale)


def test_a_pick_takes_the_visible_face_not_the_one_hidden_behind_it():
    vertices, faces = front_and_back()
    down = [0, 0, -1]
    assert pick_face(vertices, faces, [0.25, 0.5, 5], down).face in (2, 3)
    assert pick_face(vertices, faces, [0.75, 0.5, 5], down).face in (0, 1)
    # At the silhouette: a hair inside the front square's edge meets it, a hair outside
    # meets the back square behind it; the hit points are exact.
    inside = pick_face(vertices, faces, [0.5 - 1e-5, 0.5, 5], down)
    outside = pick_face(vertices, faces, [0.5 + 1e-5, 0.5, 5], down)
    assert inside.face in (2, 3) and inside.point[2] == 1.0 and inside.distance == 4.0
    assert outside.face in (0, 1) and outside.point[2] == 0.0 and outside.distance == 5.0


def test_many_picks_in_one_batch_equal_one_pick_each():
    vertices, faces = front_and_back()
    rng = np.random.default_rng(3)
    rays = [(np.array([x, y, 3.0]), np.array([dx, dy, -1.0]))
            for x, y, dx, dy in rng.uniform(-0.2, 1.2, (40, 4)) * [1, 1, 0.2, 0.2]]
    rays.append(([np.nan, 0, 1], [0, 0, -1]))  # malformed: no hit, and no failure
    batch = pick_faces(vertices, faces, rays)
    for (origin, direction), hit in zip(rays, batch):
        single = pick_face(vertices, faces, origin, direction)
        assert (hit is None) == (single is None)
        if hit is not None:
            assert hit.face == single.face and np.allclose(hit.point, single.point)
    assert batch[-1] is None and sum(h is not None for h in batch) > 10


def test_a_stroke_over_the_front_square_paints_the_front_only():
    vertices, faces = front_and_back()
    rays = [([x, 0.5, 5.0], [0, 0, -1]) for x in np.linspace(0.05, 0.45, 5)]
    assert set(stroke_faces(vertices, faces, rays, 0.01)) <= {2, 3}


def test_a_rectangle_takes_a_face_seen_past_a_silhouette_and_leaves_one_just_hidden():
    # A fine back grid seen from above; a front strip whose right edge passes a hair
    # to one side or the other of the ray to one back face's centroid.
    n = 10
    xs, ys = np.meshgrid(np.arange(n + 1.0) / n, np.arange(n + 1.0) / n, indexing="ij")
    grid = np.column_stack([xs.ravel(), ys.ravel(), np.zeros(xs.size)])
    quads = [(i * (n + 1) + j, (i + 1) * (n + 1) + j, (i + 1) * (n + 1) + j + 1, i * (n + 1) + j + 1)
             for i in range(n) for j in range(n)]
    grid_faces = np.array([t for a, b, c, d in quads for t in ((a, b, c), (a, c, d))])
    eye = np.array([0.5, 0.5, 4.0])
    camera = camera_at(eye, np.diag([1.0, -1.0, -1.0]), 40.0, 100, 100)
    centroids = face_centroids(grid, grid_faces)
    target = int(np.argmin(np.linalg.norm(centroids - [0.62, 0.5, 0], axis=1)))
    crossing = eye + (centroids[target] - eye) * (eye[2] - 0.5) / eye[2]  # the ray at z = 0.5
    for shift, seen in ((-1e-4, True), (1e-4, False)):
        strip, strip_faces = square(-1.0, crossing[0] + shift, -1.0, 2.0, 0.5)
        vertices = np.vstack([grid, strip])
        faces = np.vstack([grid_faces, strip_faces + len(grid)])
        taken = set(rectangle_faces(vertices, faces, camera, [0, 0], [100, 100]))
        assert (target in taken) == seen
        # Every back face is taken exactly when the ray to its centroid passes the strip.
        rays = centroids - eye
        crossing_x = eye[0] + rays[:, 0] * (eye[2] - 0.5) / eye[2]
        clear = set(np.flatnonzero(crossing_x > crossing[0] + shift))
        assert taken & set(range(len(grid_faces))) == clear
        assert {len(grid_faces), len(grid_faces) + 1} <= taken  # the strip itself is seen
