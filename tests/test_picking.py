"""The picking kernels (nodes/kernels/picking.py): rays, the brush, strokes, rectangles and
pose drags, on small meshes whose answers are known; and the camera the studio picks through."""

from __future__ import annotations

import numpy as np
import pytest
from studiotools import LOOKING_DOWN, grid, looking_down

from animsynth.nodes.kernels.camera import camera_at, camera_basis, project, ray_directions
from animsynth.nodes.kernels.mesh import face_centroids
from animsynth.nodes.kernels.picking import (
    JOIN_RADII,
    brush_faces,
    nearest_corner,
    pick_face,
    rectangle_faces,
    screen_turn,
    stroke_faces,
)
from animsynth.nodes.kernels.rotations import matrices_from_quaternions
from animsynth.nodes.kernels.scribble import faces_near_polyline


def test_a_ray_picks_the_face_under_it_from_either_side():
    vertices, faces = grid()
    centre = face_centroids(vertices, faces)[13]
    for side in (1.0, -1.0):
        hit = pick_face(vertices, faces, centre + [0, 0, 2 * side], [0, 0, -3 * side])
        assert hit.face == 13
        np.testing.assert_allclose(hit.point, centre, atol=1e-12)
        assert hit.distance == pytest.approx(2.0)
    # In any units: a mesh a millionth (or a million times) the size picks the same face.
    for scale in (1e-6, 1e6):
        hit = pick_face(vertices * scale, faces, (centre + [0, 0, 2]) * scale, [0, 0, -1])
        assert hit is not None and hit.face == 13


def test_the_nearest_of_two_stacked_faces_is_picked():
    vertices, faces = grid(1)
    lifted = np.vstack([vertices, vertices + [0, 0, 1]])
    stacked = np.vstack([faces, faces + len(vertices)])
    hit = pick_face(lifted, stacked, [0.2, 0.7, 5], [0, 0, -1])
    assert hit.face == 3 and hit.point[2] == pytest.approx(1.0)


@pytest.mark.parametrize("origin, direction", [
    ([0.5, 0.5, 1], [0, 0, 1]),        # pointing away
    ([9, 9, 1], [0, 0, -1]),           # beside the mesh
    ([0.5, 0.5, 1], [0, 0, 0]),        # no direction
    ([np.nan, 0, 1], [0, 0, -1]),      # malformed
])
def test_a_ray_that_misses_picks_nothing(origin, direction):
    vertices, faces = grid()
    assert pick_face(vertices, faces, origin, direction) is None


def test_the_brush_takes_the_faces_whose_centroid_is_within_its_radius():
    vertices, faces = grid()
    centroids = face_centroids(vertices, faces)
    brushed = brush_faces(vertices, faces, [2, 2, 0], 1.0)
    expected = np.flatnonzero(np.linalg.norm(centroids - [2, 2, 0], axis=1) <= 1.0)
    np.testing.assert_array_equal(brushed, expected)
    assert len(brushed) == 8  # the two triangles of each square around the corner (2, 2)
    assert len(brush_faces(vertices, faces, [2, 2, 0], 0.1)) == 0


def test_a_rectangle_takes_the_front_facing_faces_whose_centroids_fall_inside():
    vertices, faces = grid()
    camera = looking_down()
    (low, high), _ = project(camera, np.array([[1.0, 3.0, 0.0], [3.0, 1.0, 0.0]]))
    taken = rectangle_faces(vertices, faces, camera, high, low)  # corners in either order
    centroids = face_centroids(vertices, faces)
    inside = np.all((centroids[:, :2] >= 1) & (centroids[:, :2] <= 3), axis=1)
    np.testing.assert_array_equal(taken, np.flatnonzero(inside))
    assert len(taken) == 8  # the four unit squares of [1, 3] x [1, 3], two triangles each
    # From below the same faces turn their backs to the camera: none is taken.
    below = camera_at(np.array([2.0, 2.0, -10.0]), np.eye(3), 40.0, 100, 100)
    (low, high), _ = project(below, np.array([[1.0, 1.0, 0.0], [3.0, 3.0, 0.0]]))
    assert len(rectangle_faces(vertices, faces, below, low, high)) == 0
    # Behind the camera nothing projects, even inside the rectangle's screen area.
    assert len(rectangle_faces(vertices, faces, looking_down(-1.0), [0, 0], [100, 100])) == 0


def test_a_rectangle_leaves_the_faces_hidden_behind_nearer_ones():
    back, back_faces = grid(8)
    front, front_faces = grid(8)
    # A smaller grid one unit nearer the camera, over the lower-left quarter of the first.
    front = front * [0.5, 0.5, 0.0] + [0.0, 0.0, 1.0]
    vertices = np.vstack([back, front])
    faces = np.vstack([back_faces, front_faces + len(back)])
    taken = rectangle_faces(vertices, faces, looking_down(14.0, (4.0, 4.0)), [0, 0], [100, 100])
    centroids = face_centroids(vertices, faces)
    is_front = np.arange(len(faces)) >= len(back_faces)
    covered = ~is_front & np.all(centroids[:, :2] < 4.0, axis=1)
    assert set(np.flatnonzero(is_front)) <= set(taken)
    assert not set(np.flatnonzero(covered)) & set(taken)
    # Every back face outside the covered quarter, away from its edges, is taken.
    clear = ~is_front & np.any(centroids[:, :2] > 4.5, axis=1)
    assert set(np.flatnonzero(clear)) <= set(taken)


def test_a_ray_through_a_pixel_passes_through_the_point_that_projects_there():
    rotation = matrices_from_quaternions(np.array([0.1, 0.98, 0.05, 0.1]))
    camera = camera_at(np.array([0.3, 1.0, 4.0]), rotation, 50.0, 160, 100)
    point = np.array([[0.2, -0.4, 0.5]])
    pixels, depth = project(camera, point)
    direction = ray_directions(camera, pixels[0])
    along = camera.eye + depth[0] / (direction @ rotation[:, 2]) * direction
    np.testing.assert_allclose(along, point[0], atol=1e-12)
    # The camera's axes (right, up, towards the viewer) as columns: the pose node's view.
    view = camera_basis(camera.eye, camera.center, camera.up).T
    np.testing.assert_allclose(view, rotation @ LOOKING_DOWN, atol=1e-12)
    np.testing.assert_allclose(view.T @ view, np.eye(3), atol=1e-12)
    assert np.linalg.det(view) == pytest.approx(1.0)


def test_a_stroke_is_a_dab_where_each_ray_hits_and_the_faces_hit():
    vertices, faces = grid()
    centroids = face_centroids(vertices, faces)
    rays = [(centroids[0] + [0, 0, 1], [0, 0, -1]), (centroids[31] + [0, 0, 1], [0, 0, -1]),
            ([9, 9, 1], [0, 0, -1])]  # the last misses
    gap = np.linalg.norm(centroids[31] - centroids[0])  # 4.7, corner to corner
    # Dabs farther apart than JOIN_RADII radii stay apart ...
    radius = 0.9 * gap / JOIN_RADII
    apart = np.union1d(brush_faces(vertices, faces, centroids[0], radius),
                       brush_faces(vertices, faces, centroids[31], radius))
    np.testing.assert_array_equal(stroke_faces(vertices, faces, rays, radius), apart)
    # ... nearer ones are joined by the brush swept along the diagonal between them.
    radius = 1.1 * gap / JOIN_RADII
    joined = stroke_faces(vertices, faces, rays, radius)
    swept = faces_near_polyline(centroids, [centroids[0], centroids[31]], radius)
    np.testing.assert_array_equal(joined, np.flatnonzero(swept))
    diagonal = [faces_i for faces_i in range(len(faces))
                if abs(centroids[faces_i, 0] - centroids[faces_i, 1]) < 0.5]
    assert set(diagonal) <= set(joined) and len(joined) < len(faces)
    np.testing.assert_array_equal(stroke_faces(vertices, faces, rays, 1e-6), [0, 31])
    assert len(stroke_faces(vertices, faces, rays[2:], 0.8)) == 0
    hit = pick_face(vertices, faces, [0.9, 0.2, 1], [0, 0, -1])
    assert nearest_corner(vertices, faces, hit) == 5  # the vertex (1, 0, 0)


@pytest.mark.parametrize("end, aspect, degrees", [
    ((0.5, 0.4), 1.0, 90.0),     # right to up: a quarter turn counter-clockwise
    ((0.5, 0.6), 1.0, -90.0),    # right to down: clockwise
    ((0.4, 0.5), 1.0, -180.0),   # half a turn either way
    ((0.6, 0.4), 2.0, 26.565),   # a wide canvas: a screen width is twice its height
])
def test_a_pose_drag_turns_by_the_angle_swept_about_the_parts_centre(end, aspect, degrees):
    size = np.array([100.0 * aspect, 100.0])  # the canvas in pixels
    turn = screen_turn(np.multiply((0.5, 0.5), size), np.multiply((0.6, 0.5), size),
                       np.multiply(end, size))
    assert turn == pytest.approx(degrees, abs=1e-3)
