"""Marker proposals (nodes/kernels/markers.py): where the indicator says markers matter.

Known answers: the bending tube bends at its joint only, so the first proposal is
there; a hairpin strip has two flexible patches close in space but far apart on the
surface, so a marker on one must not cover the other. On Sumner's galloping horse
(slow) the proposals go to the legs, not to the nearly rigid head (the paper's Fig. 3).
"""

from __future__ import annotations

import numpy as np
import pytest
from synthetic import bending_tube, capped_tube

from animsynth.nodes.kernels.errors import InvalidInput
from animsynth.nodes.kernels.gradients import deformation_gradients
from animsynth.nodes.kernels.indicator import flexibility
from animsynth.nodes.kernels.markers import (
    SPACING,
    marker_proposals,
    surface_distance,
    vertex_flexibility,
    warped_partners,
)
from animsynth.nodes.kernels.mesh import bounding_box_diagonal, face_centroids

NONE = np.zeros(0, dtype=np.int64)


def tube_and_flexibility(scale: float = 1.0):
    """The bending tube (scaled) and its indicator."""
    tube = bending_tube()
    mesh = tube.animation.reference
    vertices = scale * mesh.vertices
    gradients = deformation_gradients(vertices, mesh.faces, scale * tube.animation.frames)
    return tube, vertices, mesh.faces, flexibility(gradients, mesh.faces)


def strip(length: float, width: float, step: float) -> tuple[np.ndarray, np.ndarray]:
    """A grid over [0, length] x [0, width] in (u, v), two triangles a cell: (n, 2) and faces."""
    us, vs = np.arange(0, length + step / 2, step), np.arange(0, width + step / 2, step)
    grid = np.stack(np.meshgrid(us, vs, indexing="ij"), axis=-1).reshape(-1, 2)
    i, j = np.meshgrid(np.arange(len(us) - 1), np.arange(len(vs) - 1), indexing="ij")
    a = (i * len(vs) + j).ravel()
    b, c, d = a + len(vs), a + 1, a + len(vs) + 1
    return grid, np.concatenate([np.column_stack([a, b, d]), np.column_stack([a, d, c])])


def hairpin(arm: float = 2.0, gap: float = 0.1, width: float = 0.5, step: float = 0.025):
    """A strip folded back on itself: arm A along +x at y = 0, a half turn of diameter
    ``gap``, arm B back above A at y = gap. Points of B are ``gap`` from A in space and
    more than 2 (arm - x) from it on the surface."""
    radius = gap / 2
    turn = np.pi * radius
    uv, faces = strip(2 * arm + turn, width, step)
    u, v = uv.T
    angle = np.clip((u - arm) / radius, 0.0, np.pi)
    x = np.where(u <= arm, u, np.where(u >= arm + turn, arm - (u - arm - turn),
                                       arm + radius * np.sin(angle)))
    y = np.where(u <= arm, 0.0, radius * (1 - np.cos(angle)))
    return np.column_stack([x, y, v]), faces


def test_vertex_flexibility_is_the_area_weighted_mean_of_its_faces():
    vertices = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [3, 0, 0], [9, 9, 9]])
    faces = np.array([[0, 1, 2], [1, 3, 2]])  # areas 0.5 and 1.0; vertex 4 is unused
    weights = vertex_flexibility(vertices, faces, np.array([0.9, 0.3]))
    np.testing.assert_allclose(weights, [0.9, 0.5, 0.5, 0.3, 0.0])


def test_the_first_proposal_lies_at_the_joint_and_the_rest_spread_around_it():
    tube, vertices, faces, flex = tube_and_flexibility()
    proposals = marker_proposals(vertices, faces, flex, NONE, 4)
    assert len(proposals) == 4 and len(set(proposals.tolist())) == 4
    band = np.zeros(len(vertices), dtype=bool)
    band[faces[tube.band]] = True
    assert band[proposals].all(), vertices[proposals]
    assert proposals[0] == np.argmax(vertex_flexibility(vertices, faces, flex))
    # Without the falloff the four would be neighbours on the most flexible ring.
    spacing = SPACING * bounding_box_diagonal(vertices)
    apart = np.linalg.norm(vertices[proposals, None] - vertices[None, proposals], axis=2)
    assert apart[np.triu_indices(4, 1)].min() > spacing


def test_a_marker_at_the_joint_keeps_proposals_away_from_it():
    _, vertices, faces, flex = tube_and_flexibility()
    first = marker_proposals(vertices, faces, flex, NONE, 1)
    held = marker_proposals(vertices, faces, flex, first, 3)
    assert first[0] not in held
    distance = surface_distance(vertices, faces, first)
    assert distance[held].min() > SPACING * bounding_box_diagonal(vertices)
    # The proposals after a pick are those a marker there leaves: accepting the first
    # proposal leaves the others as they were.
    np.testing.assert_array_equal(marker_proposals(vertices, faces, flex, NONE, 4)[1:], held)


def test_a_marker_covers_what_is_near_on_the_surface_not_what_is_near_in_space():
    vertices, faces = hairpin()
    centres = face_centroids(vertices, faces)
    # A flexible patch on arm B (above arm A's far end), most flexible in its middle and
    # half as much at its rim; nothing flexible on A.
    patch = np.array([0.4, 0.1, 0.25])
    off = np.linalg.norm(centres - patch, axis=1)
    flex = np.where((centres[:, 1] > 0.099) & (off < 0.3), 1 - off / 0.6, 0.0)
    below = np.array([int(np.argmin(np.linalg.norm(vertices - [0.4, 0.0, 0.25], axis=1)))])
    assert np.linalg.norm(vertices[below] - patch) < 0.11  # a gap of 0.1 in space
    assert surface_distance(vertices, faces, below)[np.argmax(np.linalg.norm(
        vertices - patch, axis=1) < 0.02)] > 3.0  # and over 3 on the surface
    # The marker changes nothing: the first proposal is the patch's middle. A Euclidean
    # falloff would scale that by 1 - exp(-(0.1 / s)^2) ~ 0.2 and propose its rim first.
    proposals = marker_proposals(vertices, faces, flex, below, 3)
    assert np.linalg.norm(vertices[proposals[0]] - patch) < 0.03
    np.testing.assert_array_equal(proposals, marker_proposals(vertices, faces, flex, NONE, 3))


def test_proposals_do_not_depend_on_the_meshs_units():
    _, vertices, faces, flex = tube_and_flexibility()
    # The tube's symmetry ties vertices around a ring, and round-off would break ties
    # either way: a little flexibility more towards +y and +z breaks them here.
    centres = face_centroids(vertices, faces)
    flex = flex * (1 + 0.1 * centres[:, 1] + 0.05 * centres[:, 2])
    np.testing.assert_array_equal(marker_proposals(1000 * vertices, faces, flex, NONE, 3),
                                  marker_proposals(vertices, faces, flex, NONE, 3))


def test_nothing_is_proposed_where_nothing_bends_and_count_bounds_the_list():
    _, vertices, faces, flex = tube_and_flexibility()
    assert marker_proposals(vertices, faces, np.zeros(len(faces)), NONE, 5).shape == (0,)
    assert marker_proposals(vertices, faces, flex, NONE, 0).shape == (0,)
    # One flexible face: its three corners, then nothing (the rest does not bend).
    one = np.zeros(len(faces))
    one[0] = 1.0
    assert sorted(marker_proposals(vertices, faces, one, NONE, 10)) == sorted(faces[0])


def test_a_piece_of_the_mesh_without_markers_is_not_covered_by_another_pieces():
    tube = capped_tube()
    vertices = np.concatenate([tube.vertices, tube.vertices + [0.0, 1.2, 0.0]])
    faces = np.concatenate([tube.faces, tube.faces + len(tube.vertices)])
    distance = surface_distance(vertices, faces, np.array([0]))
    assert np.isfinite(distance[:len(tube.vertices)]).all()
    assert np.isinf(distance[len(tube.vertices):]).all()


@pytest.mark.parametrize("change, message", [
    ({"face_flexibility": np.zeros(3)}, "face_flexibility has shape"),
    ({"face_flexibility": "nan"}, "finite and >= 0"),
    ({"face_flexibility": "negative"}, "finite and >= 0"),
    ({"markers": np.array([10 ** 6])}, "markers must be source vertex ids"),
    ({"markers": np.array([0.5])}, "markers must be source vertex ids"),
    ({"count": -1}, "count must be"),
    ({"count": 2.5}, "count must be"),
    ({"count": True}, "count must be"),
    ({"spacing": 0.0}, "spacing"),
    ({"spacing": float("nan")}, "spacing"),
    ({"vertices": np.zeros((4, 2))}, "vertices have shape"),
])
def test_bad_input_is_rejected_naming_the_parameter(change, message):
    _, vertices, faces, flex = tube_and_flexibility()
    arguments = {"vertices": vertices, "faces": faces, "face_flexibility": flex,
                 "markers": NONE, "count": 3, "spacing": SPACING}
    if isinstance(change.get("face_flexibility"), str):
        flex = flex.copy()
        flex[0] = np.nan if change["face_flexibility"] == "nan" else -1.0
        change = {"face_flexibility": flex}
    arguments.update(change)
    with pytest.raises(InvalidInput, match=message):
        marker_proposals(**arguments)


def test_a_partner_is_the_nearest_target_vertex_facing_the_same_way():
    # The target: a thin closed slab, its top at z = 0.01 facing up, its bottom at
    # z = -0.01 facing down. The source is the bottom alone, lifted to z = 0.005:
    # nearer the top in space, but facing down, it belongs to the bottom.
    uv, grid_faces = strip(1.0, 1.0, 0.1)
    n = len(uv)
    top = np.column_stack([uv, np.full(n, 0.01)])
    bottom = np.column_stack([uv, np.full(n, -0.01)])
    target = np.concatenate([top, bottom])
    target_faces = np.concatenate([grid_faces, grid_faces[:, ::-1] + n])
    source = bottom + [0.0, 0.0, 0.015]
    source_faces = grid_faces[:, ::-1]
    ids = np.array([0, 17, 60])
    np.testing.assert_array_equal(warped_partners(source, source_faces, target, target_faces, ids),
                                  ids + n)
    # Facing up, the same points belong to the top.
    np.testing.assert_array_equal(warped_partners(source, grid_faces, target, target_faces, ids),
                                  ids)
    assert warped_partners(source, source_faces, target, target_faces, NONE).shape == (0,)


# -- real data ---------------------------------------------------------------------------

def horse_regions(vertices: np.ndarray) -> np.ndarray:
    """Where each vertex of Sumner's horse is (gallop scale: y up from the hooves at 0 to
    the ears at 1.5, the head towards +z): 'leg' below the belly (y < 0.55), 'leg top'
    where a leg meets the torso (y < 0.8 over the front legs, z in 0.05..0.45, or the
    hind legs, z in -0.65..-0.3), 'head' beyond the neck (z > 0.5 and y > 1.15), 'tail'
    behind the rump (z < -0.65), 'body' elsewhere (torso and neck)."""
    _, y, z = vertices.T
    over_legs = ((z > 0.05) & (z < 0.45)) | ((z > -0.65) & (z < -0.3))
    return np.select([y < 0.55, (y < 0.8) & over_legs, (z > 0.5) & (y > 1.15), z < -0.65],
                     ["leg", "leg top", "head", "tail"], "body")


@pytest.mark.slow
def test_on_the_galloping_horse_the_proposals_go_to_the_legs_not_the_head(data_dir):
    gallop = np.load(data_dir / "gallop" / "horse-gallop.npz")
    vertices, faces = gallop["reference"].astype(np.float64), gallop["faces"].astype(np.int64)
    gradients = deformation_gradients(vertices, faces, gallop["frames"].astype(np.float64))
    flex = flexibility(gradients, faces)
    regions = horse_regions(vertices)
    weights = vertex_flexibility(vertices, faces, flex)
    proposals = marker_proposals(vertices, faces, flex, NONE, 8)
    print("horse gallop, first 8 proposals (vertex, region, height, flexibility):",
          [(int(v), str(regions[v]), round(float(vertices[v, 1]), 2), round(float(weights[v]), 2))
           for v in proposals])
    print("vertex flexibility by region, mean and max:",
          {r: (round(float(weights[regions == r].mean()), 4), round(float(weights[regions == r].max()), 3))
           for r in ("leg", "leg top", "body", "head", "tail")})
    assert len(proposals) == 8
    assert "head" not in regions[proposals]
    assert np.isin(regions[proposals], ["leg", "leg top"]).sum() >= 6
    # The head is nearly rigid (Fig. 3): even its most flexible vertex bends less than
    # half as much as the last proposal, and on average it bends a few percent as much
    # as where the legs meet the torso.
    head = weights[regions == "head"]
    assert head.max() < 0.5 * weights[proposals].min()
    assert head.mean() < 0.05 * weights[regions == "leg top"].mean()
