import numpy as np
import pytest
from synthetic import capped_tube
from test_partition import tube_partition

from animsynth.nodes.kernels.errors import InvalidInput
from animsynth.nodes.kernels.mesh import face_centroids
from animsynth.nodes.kernels.scribble import scribble_mask, selected_faces


def _fraction_of_part(parts, part, fraction):
    faces = np.flatnonzero(parts == part)
    scribbled = np.zeros(len(parts), dtype=bool)
    scribbled[faces[: int(fraction * len(faces))]] = True
    return scribbled


def test_scribble_majority_selects_whole_part():
    tube, parts = tube_partition()
    left = parts[tube.left][0]
    selected = selected_faces(parts, _fraction_of_part(parts, left, 0.6))
    np.testing.assert_array_equal(selected, parts == left)


def test_scribble_minority_selects_nothing():
    tube, parts = tube_partition()
    left = parts[tube.left][0]
    assert not selected_faces(parts, _fraction_of_part(parts, left, 0.4)).any()


def test_flexible_faces_are_never_selected():
    _, parts = tube_partition()
    assert not selected_faces(parts, np.ones(len(parts), dtype=bool))[parts < 0].any()


def test_vertex_ids_mark_every_face_using_them():
    tube = capped_tube()
    mask = scribble_mask(tube.vertices, tube.faces, vertex_ids=[5])
    np.testing.assert_array_equal(mask, (tube.faces == 5).any(axis=1))
    assert mask.sum() >= 3


def test_spheres_strokes_and_ids_are_united():
    tube = capped_tube()
    centroids = face_centroids(tube.vertices, tube.faces)
    sphere = scribble_mask(tube.vertices, tube.faces, spheres=[([2.0, 0, 0], 0.3)])
    np.testing.assert_array_equal(sphere, np.linalg.norm(centroids - [2.0, 0, 0], axis=1) <= 0.3)
    stroke = scribble_mask(tube.vertices, tube.faces, strokes=[([[-1.0, 0, 0], [1.0, 0, 0]], 0.6)])
    expected = (np.abs(centroids[:, 0]) <= 1.0) | (np.linalg.norm(centroids - [1, 0, 0], axis=1) <= 0.6)
    expected |= np.linalg.norm(centroids - [-1, 0, 0], axis=1) <= 0.6
    np.testing.assert_array_equal(stroke, expected)
    both = scribble_mask(tube.vertices, tube.faces, face_ids=[0], spheres=[([2.0, 0, 0], 0.3)])
    assert both[0] and (both[1:] == sphere[1:]).all()


def test_bad_scribbles_are_rejected():
    tube = capped_tube()
    with pytest.raises(InvalidInput, match="out of range"):
        scribble_mask(tube.vertices, tube.faces, face_ids=[10**6])
    with pytest.raises(InvalidInput, match="NaN"):
        scribble_mask(tube.vertices, tube.faces, spheres=[([np.nan, 0, 0], 1.0)])
    with pytest.raises(InvalidInput, match="same faces"):
        selected_faces(np.zeros(3, dtype=int), np.zeros(4, dtype=bool))
