import numpy as np
import pytest
from synthetic import bending_tube

from animsynth.nodes.kernels.errors import InvalidInput
from animsynth.nodes.kernels.gradients import deformation_gradients
from animsynth.nodes.kernels.indicator import (
    adjacent_gradient_differences,
    face_flexibility,
    flexibility,
    normalized_flexibility,
)
from animsynth.nodes.kernels.shading import blue_to_red


def _tube_flexibility(scale=1.0):
    tube = bending_tube()
    mesh = tube.animation.reference
    gradients = deformation_gradients(scale * mesh.vertices, mesh.faces, scale * tube.animation.frames)
    return tube, flexibility(gradients, mesh.faces)


def test_gradient_difference_is_max_squared_frobenius_over_frames():
    gradients = np.broadcast_to(np.eye(3), (2, 2, 3, 3)).copy()
    gradients[0, 1] = np.diag([2.0, 1.0, 1.0])  # difference 1 in frame 0
    gradients[1, 1] = np.diag([1.0, 3.0, 1.0])  # difference 4 in frame 1
    assert adjacent_gradient_differences(gradients, np.array([[0, 1]])) == pytest.approx([4.0])


def test_flexibility_is_mean_over_neighbours():
    # Two triangles sharing an edge: each has one neighbour, so both get G_01.
    faces = np.array([[0, 1, 2], [2, 1, 3]])
    gradients = np.broadcast_to(np.eye(3), (1, 2, 3, 3)).copy()
    gradients[0, 0, 0, 1] = 0.5
    assert face_flexibility(gradients, faces) == pytest.approx([0.25, 0.25])


def test_flexibility_peaks_at_tube_joint():
    tube, flex = _tube_flexibility()
    assert tube.band[np.argmax(flex)]
    assert flex[tube.band].mean() > 10 * max(flex[tube.left].mean(), flex[tube.right].mean())
    # Faces of a half with no band face among their neighbours move rigidly.
    mesh = tube.animation.reference
    x = mesh.vertices[mesh.faces].mean(axis=1)[:, 0]
    assert np.abs(flex[np.abs(x) > 0.5]).max() < 1e-9
    assert flex.min() >= 0 and flex.max() == 1.0


def test_flexibility_is_unchanged_by_scale():
    _, flex = _tube_flexibility()
    _, scaled = _tube_flexibility(1000.0)
    np.testing.assert_allclose(scaled, flex, atol=1e-9)


def test_normalization_ignores_a_single_outlier():
    raw = np.concatenate([np.linspace(0, 1, 999), [1e6]])
    normalized = normalized_flexibility(raw)
    # Dividing by the maximum would put every ordinary face below 1e-6.
    assert normalized[500] == pytest.approx(raw[500] / np.percentile(raw, 99), rel=1e-9)
    assert normalized[500] > 0.4
    assert normalized[-1] == 1.0


def test_normalization_of_rigid_animation_is_zero():
    assert not normalized_flexibility(np.zeros(10)).any()


def test_blue_to_red_endpoints_and_range():
    colors = blue_to_red(np.array([0.0, 0.5, 1.0, -3.0, 7.0, np.nan]))
    np.testing.assert_allclose(colors[[0, 1, 2]], [[0, 0, 1], [0, 1, 0], [1, 0, 0]])
    np.testing.assert_allclose(colors[[3, 4, 5]], [[0, 0, 1], [1, 0, 0], [0, 0, 1]])


def test_rejects_nan_gradients():
    gradients = np.broadcast_to(np.eye(3), (1, 2, 3, 3)).copy()
    gradients[0, 0, 0, 0] = np.nan
    with pytest.raises(InvalidInput, match="NaN"):
        face_flexibility(gradients, np.array([[0, 1, 2], [2, 1, 3]]))
