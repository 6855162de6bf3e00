"""The self_intersections node: face pairs that pass through each other, frame by frame.

Known answers: two boxes pushed into each other intersect in exactly the
pairs open3d's own brute-force triangle test finds (a different method),
and only across the boxes; a closed sphere never intersects itself.
"""

from __future__ import annotations

import numpy as np

import animsynth.nodes.steps  # noqa: F401  (registers the node types)
from animsynth.graph import Graph
from animsynth.nodes.formats import write_animation
from animsynth.nodes.kernels.intersections import intersecting_pairs, new_pairs, unique_edges
from animsynth.nodes.kernels.mesh import Animation, Mesh
from animsynth.nodes.kernels.raycast import open3d_module
from animsynth.runtime import Session
from tests.test_geodesic import icosphere


def box(low, high) -> tuple[np.ndarray, np.ndarray]:
    """A closed box, two counter-clockwise triangles a side."""
    corners = np.array([[x, y, z] for x in (low[0], high[0]) for y in (low[1], high[1])
                        for z in (low[2], high[2])], float)
    quads = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    return corners, np.array([t for a, b, c, d in quads for t in ((a, b, c), (a, c, d))])


def two_boxes(shift) -> tuple[np.ndarray, np.ndarray]:
    """The unit box and a copy moved by ``shift``: faces 0-11 and 12-23."""
    a, faces = box([0, 0, 0], [1, 1, 1])
    return np.vstack([a, a + shift]), np.vstack([faces, faces + 8])


def brute_force_pairs(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """open3d's own all-pairs triangle test, without the pairs that share a vertex."""
    o3d = open3d_module()

    mesh = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(vertices),
                                     o3d.utility.Vector3iVector(faces))
    pairs = np.asarray(mesh.get_self_intersecting_triangles()).reshape(-1, 2)
    pairs = np.unique(np.sort(pairs, axis=1), axis=0)
    shared = (faces[pairs[:, 0]][:, :, None] == faces[pairs[:, 1]][:, None, :]).any(axis=(1, 2))
    return pairs[~shared]


def test_two_interpenetrating_boxes_intersect_exactly_in_the_pairs_a_brute_force_finds():
    vertices, faces = two_boxes([0.5, 0.3, 0.4])
    pairs = intersecting_pairs(vertices, faces)
    assert len(pairs) == 12
    np.testing.assert_array_equal(pairs, brute_force_pairs(vertices, faces))
    assert (pairs[:, 0] < 12).all() and (pairs[:, 1] >= 12).all()  # always one of each box
    # In any units and anywhere: the same pairs.
    np.testing.assert_array_equal(intersecting_pairs(vertices * 1000 + 5e5, faces), pairs)
    np.testing.assert_array_equal(intersecting_pairs(vertices * 1e-4, faces), pairs)


def test_boxes_apart_or_a_closed_sphere_do_not_intersect():
    assert len(intersecting_pairs(*two_boxes([1.5, 0.3, 0.4]))) == 0
    assert len(intersecting_pairs(*icosphere(4))) == 0


def test_a_sphere_pushed_through_itself_intersects_where_it_folds():
    vertices, faces = icosphere(3)
    folded = vertices.copy()
    top = folded[:, 1] > 0.5
    # The cap pushed down through the body and out of its bottom, a little askew so that
    # no edge passes exactly through another (a touch, which the two methods may differ on).
    folded[top] += [0.0123, -1.3, 0.0071]
    pairs = intersecting_pairs(folded, faces)
    assert len(pairs) > 0
    np.testing.assert_array_equal(pairs, brute_force_pairs(folded, faces))


def test_edges_are_listed_once_with_their_two_faces():
    _, faces = icosphere(2)
    edges, incidences = unique_edges(faces)
    assert len(edges) == 3 * len(faces) // 2  # closed manifold
    assert (np.bincount(incidences[:, 0]) == 2).all()


def test_new_pairs_are_those_the_rest_pose_does_not_have():
    rest = np.array([[0, 5], [1, 7]])
    np.testing.assert_array_equal(new_pairs(np.array([[0, 5], [2, 9]]), rest), [[2, 9]])
    assert new_pairs(np.zeros((0, 2), np.int64), rest).shape == (0, 2)


def test_the_node_counts_pairs_per_frame_and_warns_when_the_rest_pose_is_clean(tmp_path):
    apart, faces = two_boxes([1.5, 0.3, 0.4])
    into, _ = two_boxes([0.5, 0.3, 0.4])
    animation = Animation(Mesh(apart, faces), np.stack([apart, into, apart]), fps=12)
    write_animation(tmp_path / "boxes.npz", animation)
    g = Graph(tmp_path)
    boxes = g.add("boxes", "load_animation", path="boxes.npz")
    g.add("hits", "self_intersections", animation=boxes)
    result = Session(g, cache_dir=False).run()
    assert result.ok, result.failures
    np.testing.assert_array_equal(result["hits.counts"], [0, 12, 0])
    pairs = result["hits.pairs"]
    assert (pairs[:, 0] == 1).all() and len(pairs) == 12
    involved = np.zeros(len(faces))
    involved[pairs[:, 1:].ravel()] = 1
    np.testing.assert_array_equal(result["hits.faces"], involved)
    assert any("intersects itself where its rest pose does not" in w
               for w in result.states["hits"].warnings)
