"""Geodesic distances by the heat method (geodesic_weights, paper section 4 and Fig. 11).

On a sphere the answer is known: the great-circle distance R arccos(p . s / R^2).
"""

from __future__ import annotations

import numpy as np
import pytest

from animsynth.nodes.kernels.mesh import bounding_box_diagonal, face_centroids
from animsynth.nodes.kernels.weights import geodesic_weights, heat_method_distance, scribble_distance


def icosphere(levels: int, radius: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """A sphere of 20 * 4^levels nearly equal triangles, counter-clockwise from outside."""
    t = (1 + 5 ** 0.5) / 2
    vertices = np.array([[-1, t, 0], [1, t, 0], [-1, -t, 0], [1, -t, 0], [0, -1, t], [0, 1, t],
                         [0, -1, -t], [0, 1, -t], [t, 0, -1], [t, 0, 1], [-t, 0, -1], [-t, 0, 1]],
                        float)
    faces = np.array([[0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11], [1, 5, 9],
                      [5, 11, 4], [11, 10, 2], [10, 7, 6], [7, 1, 8], [3, 9, 4], [3, 4, 2],
                      [3, 2, 6], [3, 6, 8], [3, 8, 9], [4, 9, 5], [2, 4, 11], [6, 2, 10],
                      [8, 6, 7], [9, 8, 1]])
    for _ in range(levels):
        # Split every edge at its midpoint (one new vertex per edge), each face into four.
        sides = np.sort(faces[:, [[0, 1], [1, 2], [2, 0]]], axis=2).reshape(-1, 2)
        edges, which = np.unique(sides, axis=0, return_inverse=True)
        middle = len(vertices) + which.reshape(-1, 3)  # midpoints of edges ab, bc, ca
        vertices = np.vstack([vertices, vertices[edges].mean(axis=1)])
        a, b, c = faces.T
        ab, bc, ca = middle.T
        faces = np.concatenate([np.column_stack(f) for f in
                                ((a, ab, ca), (b, bc, ab), (c, ca, bc), (ab, bc, ca))])
    return radius * vertices / np.linalg.norm(vertices, axis=1, keepdims=True), faces


@pytest.mark.parametrize("radius", [1.0, 1000.0])
def test_heat_method_distance_on_a_sphere_is_within_2_percent_of_the_great_circle(radius):
    vertices, faces = icosphere(4, radius)
    source = 0
    exact = radius * np.arccos(np.clip(vertices @ vertices[source] / radius ** 2, -1, 1))
    found = heat_method_distance(vertices, faces, np.array([source]))
    assert np.abs(found - exact).max() < 0.02 * np.pi * radius
    far = exact > 0.2 * np.pi * radius  # away from the source, relative error is small too
    assert np.abs(found[far] / exact[far] - 1).max() < 0.02


def test_scribble_distance_is_geodesic_from_the_scribbled_faces():
    vertices, faces = icosphere(4)
    centroids = face_centroids(vertices, faces)
    cap = centroids[:, 1] > 0.95  # a small cap around the north pole
    distance = scribble_distance(vertices, faces, cap)
    assert (distance[cap] < 0.05).all()
    # From the cap's rim (latitude arcsin 0.95) down to the south pole: pi/2 + asin(0.95).
    south = np.argmin(centroids[:, 1])
    rim = np.arccos(0.95)
    assert distance[south] == pytest.approx(np.pi - rim, rel=0.03)


def test_geodesic_weights_fall_off_over_their_distance_on_a_sphere():
    vertices, faces = icosphere(3)
    centroids = face_centroids(vertices, faces)
    cap = centroids[:, 1] > 0.9
    band = 0.3  # of the diagonal (2 sqrt 3 for the unit sphere's box)
    weights = geodesic_weights(vertices, faces, cap, band)
    reach = scribble_distance(vertices, faces, cap) / bounding_box_diagonal(vertices)
    assert (weights[cap] == 1).all() and (weights[reach >= band] == 0).all()
    inner = ~cap & (reach < 0.3 * band)
    outer = ~cap & (reach > 0.7 * band) & (reach < band)
    assert weights[inner].mean() > 0.6 and weights[outer].mean() < 0.4
    # A pieces the scribble does not reach keeps the base: weight 0.
    other, other_faces = icosphere(2)
    both = np.vstack([vertices, other + 5.0])
    both_faces = np.vstack([faces, other_faces + len(vertices)])
    scribble = np.concatenate([cap, np.zeros(len(other_faces), bool)])
    assert (geodesic_weights(both, both_faces, scribble, band)[len(faces):] == 0).all()
