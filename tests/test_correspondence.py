import numpy as np
import pytest
import scipy.sparse as sp
from synthetic import bending_tube, capped_tube

from animsynth.nodes.kernels.correspondence import (
    compatible_faces,
    fallback_warning,
    map_face_field,
    map_gradients,
    match_faces,
)
from animsynth.nodes.kernels.errors import InvalidInput


def _sheet(z, flip, n=10):
    u, v = np.meshgrid(np.linspace(0, 1, n), np.linspace(0, 1, n), indexing="ij")
    vertices = np.stack([u.ravel(), v.ravel(), np.full(n * n, z)], 1)
    a = (np.arange(n - 1)[:, None] * n + np.arange(n - 1)[None, :]).ravel()
    faces = np.concatenate([np.stack([a, a + n, a + 1], 1), np.stack([a + 1, a + n, a + n + 1], 1)])
    return vertices, faces[:, ::-1] if flip else faces


def _nudged(vertices):
    """The same shape moved by 0.1% of its size: close, but no face coincides."""
    return vertices + 1e-3 * np.ptp(vertices, axis=0).max()


def test_a_mesh_corresponds_to_itself_face_for_face():
    tube = capped_tube()
    operator = compatible_faces(tube.vertices, tube.faces, tube.vertices, tube.faces)
    assert (operator != sp.identity(tube.faces.shape[0], format="csr")).nnz == 0


@pytest.mark.parametrize("precision", ["9 digits", "float32"])
def test_a_mesh_stored_at_lower_precision_still_corresponds_face_for_face(precision):
    # The rest pose through an OBJ at 9 significant digits, or through float32: the
    # centroids differ by round-off, which must not blur a face with its neighbours.
    tube = capped_tube()
    vertices = tube.vertices @ np.array([[0.8, 0.6, 0.0], [-0.6, 0.8, 0.0], [0.0, 0.0, 1.0]]) + 0.123
    stored = (np.array([float(f"{x:.9g}") for x in vertices.ravel()]).reshape(vertices.shape)
              if precision == "9 digits" else vertices.astype(np.float32).astype(np.float64))
    assert np.abs(stored - vertices).max() > 0
    operator = compatible_faces(vertices, tube.faces, stored, tube.faces)
    assert (operator.getnnz(axis=1) == 1).all()
    np.testing.assert_array_equal(operator.indices, np.arange(tube.faces.shape[0]))


def test_kernel_narrows_continuously_as_the_meshes_come_together():
    # A copy of the tube sliding along itself by a fraction of a face: the farther
    # it is off, the more of its neighbourhood a face averages, never a jump.
    tube = capped_tube()
    size = np.sqrt(np.mean(np.sum(np.cross(*(tube.vertices[tube.faces[:, 1:]]
                                           - tube.vertices[tube.faces[:, :1]]).transpose(1, 0, 2)) ** 2,
                                  axis=-1)) / 4)
    own = []
    for offset in (1e-6, 1e-3, 1e-2, 1e-1, 0.5):
        moved = tube.vertices + np.array([0.0, 0.0, offset * size])
        operator = compatible_faces(tube.vertices, tube.faces, moved, tube.faces)
        own.append(float(np.median(operator.diagonal())))
    assert own[0] > 1 - 1e-9
    assert all(a >= b for a, b in zip(own, own[1:]))
    assert own[-1] < 0.6


def test_a_nearby_mesh_averages_several_faces_with_rows_summing_to_one():
    tube = capped_tube()
    operator = compatible_faces(tube.vertices, tube.faces, _nudged(tube.vertices), tube.faces)
    np.testing.assert_allclose(np.asarray(operator.sum(axis=1)).ravel(), 1.0)
    assert (operator.diagonal() > 0).all()
    assert operator.getnnz(axis=1).mean() > 1


def test_opposite_normals_are_not_compatible():
    top, top_faces = _sheet(0.0, flip=False)
    bottom, bottom_faces = _sheet(0.005, flip=True)
    vertices = np.concatenate([_nudged(top), bottom])
    faces = np.concatenate([top_faces, bottom_faces + len(top)])
    operator = compatible_faces(top, top_faces, vertices, faces, radius=0.1).tocoo()
    # The flipped sheet lies within the radius but faces away: only its fallback
    # (one nearest face per row) may point at the top sheet.
    flipped_rows = operator.row >= len(top_faces)
    assert operator.getnnz(axis=1)[len(top_faces):].max() == 1
    assert (operator.getnnz(axis=1)[: len(top_faces)] > 1).all()
    assert flipped_rows.sum() == len(bottom_faces)


def test_far_target_faces_still_get_their_nearest_source_face():
    source, faces = _sheet(0.0, flip=False)
    target = source + np.array([0.0, 0.0, 5.0])
    operator = compatible_faces(source, faces, target, faces)
    assert (operator.getnnz(axis=1) == 1).all()
    np.testing.assert_array_equal(operator.tocsr().indices, np.arange(len(faces)))


def test_neighbour_cap_and_scale_invariance():
    tube = capped_tube()
    near = _nudged(tube.vertices)
    capped = compatible_faces(tube.vertices, tube.faces, near, tube.faces, radius=0.2, max_neighbours=5)
    assert capped.getnnz(axis=1).max() == 5
    plain = compatible_faces(tube.vertices, tube.faces, near, tube.faces, 0.05, 10**4)
    scaled = compatible_faces(1000 * tube.vertices, tube.faces, 1000 * near, tube.faces, 0.05, 10**4)
    assert (abs(plain - scaled) > 1e-12).nnz == 0
    np.testing.assert_array_equal(plain.indptr, scaled.indptr)


def test_far_target_faces_are_counted_as_fallbacks_and_warned_about():
    source, faces = _sheet(0.0, flip=False)
    # One sheet on the source, two more far above it on the target.
    target = np.concatenate([source, source + [0.0, 0.0, 5.0], source + [0.0, 0.0, 6.0]])
    match = match_faces(source, faces, target, np.concatenate([faces + c * len(source) for c in range(3)]))
    np.testing.assert_array_equal(match.fell_back, np.arange(3 * len(faces)) >= len(faces))
    message = fallback_warning(match.fell_back, 0.02)
    assert message.startswith(f"{2 * len(faces)} of {3 * len(faces)} target faces (67%) have no "
                              "compatible source face within the radius (0.02 of the diagonal)")
    # Half of them or fewer is not notable: a partial source leaves that much unmatched.
    assert fallback_warning(match.fell_back[: 2 * len(faces)], 0.02) is None


def test_mapped_gradients_are_weighted_row_averages():
    tube = bending_tube(n_frames=2)
    mesh = tube.animation.reference
    operator = compatible_faces(mesh.vertices, mesh.faces, _nudged(mesh.vertices), mesh.faces)
    gradients = np.random.default_rng(0).normal(size=(2, mesh.n_faces, 3, 3))
    mapped = map_gradients(operator, gradients)
    row = 7
    members, weights = operator[row].indices, operator[row].data
    assert len(members) > 1
    np.testing.assert_allclose(weights.sum(), 1.0)
    np.testing.assert_allclose(mapped[1, row], np.einsum("j,jab->ab", weights, gradients[1, members]))
    np.testing.assert_allclose(map_face_field(operator, np.ones(mesh.n_faces)), 1.0)
    with pytest.raises(InvalidInput, match="one per source face"):
        map_face_field(operator, np.ones(3))
