"""Skeletons: named joints in a hierarchy, the bone shapes around them, forward
kinematics, and skinning.

A :class:`Skeleton` is a tree of joints with rest positions; every joint but
the root ends one bone, the segment from its parent to it, and that bone
carries a round cone (:class:`animsynth.nodes.kernels.implicit.RoundCones`) whose
smooth union is the creature's body. Bone ``i`` is the bone that ends at
joint ``i``; arrays indexed by bone have a row for the root that is unused.

Posing. Each frame gives every bone a rotation about its start (its parent
joint), expressed in rest-pose world axes, and optionally a stretch along
the bone and a radial scale across it; the root gets a rotation about its
rest position and a translation. Rotations accumulate down the tree; a
bone's stretch moves its children but does not scale them.

Skinning is linear blend skinning (LBS), not dual quaternions: the morph
motions scale bones (longer necks, thicker bodies), which LBS blends as
affine maps and dual quaternions cannot represent, and the motions here bend
joints rather than twist them, so LBS's candy-wrapper collapse under twist
does not arise. Weights come from each vertex's distance to every bone's
surface (zero on the bone it lies on), so they are smooth across joints.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from animsynth.nodes.kernels.errors import InvalidInput
from animsynth.nodes.kernels.implicit import RoundCones, round_cone_distances
from animsynth.nodes.kernels.parallel import threaded_blocks
from animsynth.nodes.kernels.rotations import axis_angle_quaternions, matrices_from_quaternions

# Default smooth-union width of a bone with its parent, relative to the bone's start radius.
BLEND_FRACTION = 0.5
# Bones that move each vertex.
INFLUENCES = 4
# Width of the skinning weights' fall-off across a joint, relative to the bone's mean radius.
WEIGHT_FALLOFF = 0.5
# Vertices skinned at a time: their (vertices x bones x 3) temporaries stay a few MB
# (a 500,000-vertex creature's were 370 MB each), and blocks run on every core.
SKIN_BLOCK = 8192


@dataclass(frozen=True, eq=False)
class Skeleton:
    """A joint hierarchy with the bone shapes around it.

    Attributes
    ----------
    names : tuple of j str, unique
    parents : (j,) int64 array, parent joint of each joint; -1 for the root at
        index 0; every parent comes before its children
    positions : (j, 3) float64 array, rest positions
    radii : (j, 2) float64 array, radius of bone i at its start (the parent
        joint) and at its end (joint i); row 0 unused
    normals : (j, 3) float64 array, unit, perpendicular to bone i: the
        direction it is flattened across; row 0 unused
    flatness : (j,) float64 array in (0, 1], 1 for a round bone
    blends : (j,) float64 array, smooth-union width of bone i with the bones
        before it; row 0 unused
    """

    names: tuple
    parents: np.ndarray
    positions: np.ndarray
    radii: np.ndarray
    normals: np.ndarray
    flatness: np.ndarray
    blends: np.ndarray

    @property
    def n_joints(self) -> int:
        return len(self.names)

    def index(self, name: str) -> int:
        """Index of the joint called ``name``."""
        try:
            return self.names.index(name)
        except ValueError:
            raise InvalidInput(f"no joint {name!r}; joints are {list(self.names)}") from None


class SkeletonBuilder:
    """Assembles a :class:`Skeleton` one bone at a time, parents first.

    Parameters
    ----------
    root : str, name of the root joint
    position : (3,) float, its rest position
    """

    def __init__(self, root: str, position) -> None:
        self._names = [root]
        self._parents = [-1]
        self._positions = [np.asarray(position, dtype=np.float64)]
        self._radii = [(0.0, 0.0)]
        self._normals = [np.zeros(3)]
        self._flatness = [1.0]
        self._blends = [0.0]

    def bone(self, name: str, parent: str, position, radii: tuple[float, float],
             flat_normal=None, flatness: float = 1.0, blend: float | None = None) -> None:
        """Add joint ``name`` under ``parent`` and the bone between them.

        Parameters
        ----------
        name : str, new and unique
        parent : str, an existing joint
        position : (3,) float, rest position of the new joint
        radii : (start, end) bone radii
        flat_normal : (3,) float or None, direction to flatten the bone across
            (made perpendicular to the bone); None for a round bone
        flatness : float in (0, 1], cross-section half-width along ``flat_normal``
            relative to the radius
        blend : float or None, smooth-union width; None for
            ``BLEND_FRACTION`` times the start radius
        """
        if name in self._names:
            raise ValueError(f"joint {name!r} is defined twice")
        position = np.asarray(position, dtype=np.float64)
        axis = position - self._positions[self._names.index(parent)]
        self._names.append(name)
        self._parents.append(self._names.index(parent))
        self._positions.append(position)
        self._radii.append((float(radii[0]), float(radii[1])))
        self._normals.append(_perpendicular_unit(axis, flat_normal))
        self._flatness.append(float(flatness))
        self._blends.append(BLEND_FRACTION * radii[0] if blend is None else float(blend))

    def build(self) -> Skeleton:
        """The skeleton of the bones added so far."""
        skeleton = Skeleton(
            names=tuple(self._names),
            parents=np.array(self._parents, dtype=np.int64),
            positions=np.array(self._positions),
            radii=np.array(self._radii),
            normals=np.array(self._normals),
            flatness=np.array(self._flatness),
            blends=np.array(self._blends),
        )
        check_skeleton(skeleton)
        return skeleton


def _perpendicular_unit(axis: np.ndarray, direction) -> np.ndarray:
    unit = axis / np.linalg.norm(axis)
    if direction is None:
        # Any perpendicular will do for a round bone: cross with the least aligned axis.
        direction = np.cross(unit, np.eye(3)[np.argmin(np.abs(unit))])
    direction = np.asarray(direction, dtype=np.float64)
    direction = direction - direction.dot(unit) * unit
    return direction / np.linalg.norm(direction)


def check_skeleton(skeleton: Skeleton) -> None:
    """Reject bones whose round cone is not defined.

    Raises
    ------
    InvalidInput
        a bone of zero length, or one sphere inside the other
        (|r_start - r_end| >= length), or a radius or flatness not positive.
    """
    lengths = bone_lengths(skeleton)
    for i in range(1, skeleton.n_joints):
        r0, r1 = skeleton.radii[i]
        name = skeleton.names[i]
        if not lengths[i] > abs(r0 - r1):
            raise InvalidInput(f"bone {name!r}: length {lengths[i]:.4g} must exceed the "
                               f"difference of its radii {r0:.4g} and {r1:.4g}")
        if min(r0, r1) <= 0.0 or not 0.0 < skeleton.flatness[i] <= 1.0:
            raise InvalidInput(f"bone {name!r}: radii and flatness must be positive "
                               "(flatness at most 1)")


def bone_vectors(skeleton: Skeleton) -> np.ndarray:
    """Rest vector from each joint's parent to it; the root's from the origin.

    Returns
    -------
    (j, 3) float64 array
    """
    parents = np.where(skeleton.parents < 0, 0, skeleton.parents)
    vectors = skeleton.positions - skeleton.positions[parents]
    vectors[0] = skeleton.positions[0]
    return vectors


def bone_lengths(skeleton: Skeleton) -> np.ndarray:
    """Rest length of every bone (the root's: its distance from the origin).

    Returns
    -------
    (j,) float64 array
    """
    return np.linalg.norm(bone_vectors(skeleton), axis=1)


def resized_skeleton(skeleton: Skeleton, length_factors: np.ndarray,
                     radius_factors: np.ndarray) -> Skeleton:
    """The skeleton with each bone's length and radii scaled.

    Children keep their directions from their parents; the root's factor
    scales its position from the origin, so all factors equal to ``s`` scale
    the whole skeleton by ``s``.

    Parameters
    ----------
    skeleton : Skeleton with j joints
    length_factors : (j,) float array > 0
    radius_factors : (j,) float array > 0, applied to radii and blend widths

    Returns
    -------
    Skeleton
    """
    vectors = bone_vectors(skeleton) * np.asarray(length_factors, dtype=np.float64)[:, None]
    positions = np.empty_like(vectors)
    positions[0] = vectors[0]
    for i in range(1, skeleton.n_joints):
        positions[i] = positions[skeleton.parents[i]] + vectors[i]
    factors = np.asarray(radius_factors, dtype=np.float64)
    resized = Skeleton(
        names=skeleton.names, parents=skeleton.parents, positions=positions,
        radii=skeleton.radii * factors[:, None], normals=skeleton.normals,
        flatness=skeleton.flatness, blends=skeleton.blends * factors,
    )
    check_skeleton(resized)
    return resized


def skeleton_cones(skeleton: Skeleton) -> RoundCones:
    """The round cones of bones 1 .. j-1 (cone c is the bone ending at joint c + 1).

    Returns
    -------
    RoundCones with j - 1 cones
    """
    bones = slice(1, None)
    return RoundCones(
        starts=skeleton.positions[skeleton.parents[bones]],
        ends=skeleton.positions[bones],
        start_radii=skeleton.radii[bones, 0],
        end_radii=skeleton.radii[bones, 1],
        normals=skeleton.normals[bones],
        flatness=skeleton.flatness[bones],
        blends=skeleton.blends[bones],
    )


def joint_radii(skeleton: Skeleton) -> np.ndarray:
    """Body radius at every joint: the end radius of its bone; the root's, its widest child's start.

    Returns
    -------
    (j,) float64 array
    """
    radii = skeleton.radii[:, 1].copy()
    children = skeleton.parents == 0
    radii[0] = skeleton.radii[children, 0].max() if children.any() else 0.0
    return radii


def joint_rotations(n_frames: int, n_joints: int,
                    channels: list[tuple[int, np.ndarray, np.ndarray]]) -> np.ndarray:
    """Per-frame rotation of every bone from axis-angle channels.

    Parameters
    ----------
    n_frames, n_joints : int
    channels : list of (joint, axis (3,), angles (k,)): bone ``joint``
        rotates by ``angles`` (radians) about ``axis`` (rest-pose world axes).
        Channels on one joint compose, later ones applied after earlier ones.

    Returns
    -------
    (k, j, 3, 3) float64 array, identity for joints with no channel
    """
    rotations = np.broadcast_to(np.eye(3), (n_frames, n_joints, 3, 3)).copy()
    for joint, axis, angles in channels:
        quaternions = axis_angle_quaternions(np.broadcast_to(axis, (n_frames, 3)), angles)
        rotations[:, joint] = matrices_from_quaternions(quaternions) @ rotations[:, joint]
    return rotations


def bone_transforms(skeleton: Skeleton, rotations: np.ndarray,
                    root_offsets: np.ndarray | None = None,
                    scales: np.ndarray | None = None) -> np.ndarray:
    """Forward kinematics: the affine map of every bone in every frame.

    Bone i maps a rest point x to ``E_p + G_i S_i (x - P_p)``, where ``P_p``
    is the rest position of its parent joint, ``E_p`` where the parent joint
    has moved to, ``G_i`` the product of the rotations from the root down to
    bone i, and ``S_i`` the bone's stretch (along it) and radial scale
    (across it). The root maps x to ``P_0 + t + R_0 (x - P_0)``.

    Parameters
    ----------
    skeleton : Skeleton with j joints
    rotations : (k, j, 3, 3) float array, each bone's rotation about its start
    root_offsets : (k, 3) float array or None, translation of the root
    scales : (k, j, 2) float array or None, (along, across) scale of each bone;
        the root's row is unused

    Returns
    -------
    (k, j, 3, 4) float64 array, ``[A | t]`` with the map x -> A x + t
    """
    k, j = rotations.shape[:2]
    vectors = bone_vectors(skeleton)
    lengths = np.linalg.norm(vectors, axis=1, keepdims=True)
    # The root's row (its offset from the origin, maybe zero) is never scaled.
    units = np.divide(vectors, lengths, out=np.zeros_like(vectors), where=lengths > 0)
    along = np.einsum("ja,jb->jab", units, units)
    transforms = np.zeros((k, j, 3, 4))
    global_rotations = np.empty((k, j, 3, 3))
    moved = np.empty((k, j, 3))
    offsets = np.zeros((k, 3)) if root_offsets is None else np.asarray(root_offsets)
    rest = skeleton.positions
    global_rotations[:, 0] = rotations[:, 0]
    moved[:, 0] = rest[0] + offsets
    transforms[:, 0, :, :3] = rotations[:, 0]
    transforms[:, 0, :, 3] = moved[:, 0] - rotations[:, 0] @ rest[0]
    for i in range(1, j):
        p = skeleton.parents[i]
        global_rotations[:, i] = global_rotations[:, p] @ rotations[:, i]
        linear = global_rotations[:, i]
        if scales is not None:
            stretch = (scales[:, i, 0, None, None] * along[i]
                       + scales[:, i, 1, None, None] * (np.eye(3) - along[i]))
            linear = linear @ stretch
        transforms[:, i, :, :3] = linear
        transforms[:, i, :, 3] = moved[:, p] - linear @ rest[p]
        moved[:, i] = moved[:, p] + linear @ vectors[i]
    return transforms


@dataclass(frozen=True, eq=False)
class Skin:
    """Linear-blend-skinning weights: a few bones per vertex.

    Attributes
    ----------
    bones : (n, c) int64 array, joint index of the bone (never the root)
    weights : (n, c) float64 array, non-negative, rows sum to 1
    """

    bones: np.ndarray
    weights: np.ndarray


def skinning_weights(vertices: np.ndarray, skeleton: Skeleton,
                     influences: int = INFLUENCES, falloff: float = WEIGHT_FALLOFF) -> Skin:
    """Bone weights from each vertex's distance to the surface of every bone.

    A bone's score is ``-(max(d, 0) / (falloff * mean radius))^2`` for the
    vertex's signed distance ``d`` to its round cone; the ``influences``
    best-scoring bones get weights by a softmax of their scores. A vertex
    lies on the surface of the bones it belongs to (d = 0 there), so weights
    are shared evenly at a joint and fade over about a radius on each side.

    Parameters
    ----------
    vertices : (n, 3) float array, on the skeleton's surface
    skeleton : Skeleton with at least ``influences`` bones
    influences : int >= 1
    falloff : float > 0

    Returns
    -------
    Skin with c = min(influences, j - 1)
    """
    cones = skeleton_cones(skeleton)
    widths = falloff * 0.5 * (cones.start_radii + cones.end_radii)
    c = min(influences, cones.n_cones)
    best = np.empty((len(vertices), c), dtype=np.int64)
    weights = np.empty((len(vertices), c))

    def skin(rows: slice) -> None:
        distances = np.maximum(round_cone_distances(vertices[rows], cones), 0.0)
        scores = -((distances / widths) ** 2)
        chosen = np.argpartition(-scores, c - 1, axis=1)[:, :c]
        chosen_scores = np.take_along_axis(scores, chosen, axis=1)
        order = np.argsort(-chosen_scores, axis=1, kind="stable")
        best[rows] = np.take_along_axis(chosen, order, axis=1)
        chosen_scores = np.take_along_axis(chosen_scores, order, axis=1)
        weights[rows] = np.exp(chosen_scores - chosen_scores[:, :1])
        weights[rows] /= weights[rows].sum(axis=1, keepdims=True)

    threaded_blocks(skin, len(vertices), SKIN_BLOCK)
    return Skin(bones=(best + 1).astype(np.int64), weights=weights)


def skinned_vertices(vertices: np.ndarray, skin: Skin, transforms: np.ndarray) -> np.ndarray:
    """Linear blend skinning: each vertex moved by the weighted sum of its bones' maps.

    Parameters
    ----------
    vertices : (n, 3) float array, rest positions
    skin : Skin over n vertices
    transforms : (k, j, 3, 4) float array from :func:`bone_transforms`

    Returns
    -------
    (k, n, 3) float64 array
    """
    homogeneous = np.concatenate([vertices, np.ones((len(vertices), 1))], axis=1)
    frames = np.empty((len(transforms), len(vertices), 3))

    def pose(block: slice) -> None:
        # One frame at a time keeps the (n, c, 3, 4) gather small; frames on every core.
        for f in range(len(transforms))[block]:
            blended = np.einsum("nc,ncab->nab", skin.weights, transforms[f][skin.bones])
            frames[f] = np.einsum("nab,nb->na", blended, homogeneous)

    threaded_blocks(pose, len(transforms), 1)
    return frames
