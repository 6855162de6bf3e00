"""Procedural creatures: the source and target animations of the embedded demo.

So that the product runs on a fresh machine with no data files (SPEC 5),
every example the paper shows can be generated: a bird that flaps, a
quadruped that gallops or morphs (Fig. 10), a biped that waves its arms, a
lizard that swings its tail (Fig. 9), the winged, four-legged, two-armed
"celestial monster" of Fig. 1 that breathes and stomps, and a head with
regional expressions (Fig. 11).

Each creature is a skeleton (:mod:`animsynth.nodes.kernels.skeleton`) whose round
cones are smoothly united and polygonized into a closed, oriented, genus-0
mesh (:mod:`animsynth.nodes.kernels.implicit`). Skeleton motions move it by linear
blend skinning; the head's expressions are smooth regional displacements
instead, with no rigid parts, as the paper's face example needs.

Conventions: +x is forward (where the creature looks), +y up, +z the
creature's left; at ``size`` 1 a creature is about 2 units long or tall.
A ``seed`` varies the proportions (symmetrically: a left bone and its right
mirror get the same factors); the same seed gives the same arrays.

Looping motions run one cycle over ``frames`` at phase ``2 pi f / frames``;
those that start from the rest pose (``STARTS_AT_REST``) have frame 0 equal
to the reference mesh. The morph runs once from the reference to its end
shape.

Landmarks are named surface vertices next to skeleton joints ("shoulder_left",
"wing_tip_right", "foot_front_left", "head_top", "tail_tip", "belly", ...),
placed at the flexible places where markers matter most. Creatures that
share names get markers between them with :func:`landmark_markers`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from animsynth.nodes.kernels.errors import InvalidInput
from animsynth.nodes.kernels.implicit import cone_surface
from animsynth.nodes.kernels.mesh import Mesh
from animsynth.nodes.kernels.skeleton import (
    Skeleton,
    SkeletonBuilder,
    Skin,
    bone_transforms,
    joint_radii,
    joint_rotations,
    resized_skeleton,
    skeleton_cones,
    skinned_vertices,
    skinning_weights,
)

SIDES = (("left", 1.0), ("right", -1.0))
X, Y, Z = np.eye(3)


# --------------------------------------------------------------------------
# Skeletons. Paired bones are written once for the left side ("{side}" in
# their names) and mirrored across the x-y plane for the right.


def _pair(builder: SkeletonBuilder, name: str, parent: str, position, radii,
          flat_normal=None, flatness: float = 1.0) -> None:
    for side, sign in SIDES:
        mirror = np.array([1.0, 1.0, sign])
        normal = None if flat_normal is None else mirror * np.asarray(flat_normal, dtype=float)
        builder.bone(name.format(side=side), parent.format(side=side),
                     mirror * np.asarray(position, dtype=float), radii,
                     flat_normal=normal, flatness=flatness)


def _wings(b: SkeletonBuilder, parent: str, root, elbow, wrist, tip, scale: float) -> None:
    """Eagle-like wings: blades flattened across y, widest at the elbow."""
    _pair(b, "wing_root_{side}", parent, root, (0.08 * scale, 0.08 * scale))
    _pair(b, "wing_elbow_{side}", "wing_root_{side}", elbow, (0.2 * scale, 0.18 * scale),
          flat_normal=Y, flatness=0.3)
    _pair(b, "wing_wrist_{side}", "wing_elbow_{side}", wrist, (0.18 * scale, 0.15 * scale),
          flat_normal=Y, flatness=0.3)
    _pair(b, "wing_tip_{side}", "wing_wrist_{side}", tip, (0.15 * scale, 0.075 * scale),
          flat_normal=Y, flatness=0.45)


def _quadruped_legs(b: SkeletonBuilder, front_parent: str, hind_parent: str,
                    front_x: float, hind_x: float, height: float, width: float,
                    scale: float) -> None:
    """Four horse-like legs: hip, knee, ankle, hoof; the hind knee forward, hock back."""
    h, s = height, scale
    _pair(b, "hip_front_{side}", front_parent, (front_x, 0.92 * h, width), (0.1 * s, 0.1 * s))
    _pair(b, "knee_front_{side}", "hip_front_{side}", (front_x + 0.05, 0.55 * h, width),
          (0.12 * s, 0.075 * s))
    _pair(b, "ankle_front_{side}", "knee_front_{side}", (front_x + 0.05, 0.25 * h, width),
          (0.07 * s, 0.06 * s))
    _pair(b, "foot_front_{side}", "ankle_front_{side}", (front_x + 0.07, 0.05 * h, width),
          (0.06 * s, 0.07 * s))
    _pair(b, "hip_back_{side}", hind_parent, (hind_x, 0.92 * h, width), (0.12 * s, 0.12 * s))
    _pair(b, "knee_back_{side}", "hip_back_{side}", (hind_x + 0.1, 0.62 * h, width),
          (0.14 * s, 0.08 * s))
    _pair(b, "ankle_back_{side}", "knee_back_{side}", (hind_x - 0.07, 0.3 * h, width),
          (0.07 * s, 0.06 * s))
    _pair(b, "foot_back_{side}", "ankle_back_{side}", (hind_x - 0.03, 0.05 * h, width),
          (0.06 * s, 0.07 * s))


def _arms(b: SkeletonBuilder, parent: str, shoulder, elbow, wrist, hand, scale: float) -> None:
    """Human-like arms hanging out to the sides."""
    s = scale
    _pair(b, "shoulder_{side}", parent, shoulder, (0.07 * s, 0.075 * s))
    _pair(b, "elbow_{side}", "shoulder_{side}", elbow, (0.075 * s, 0.055 * s))
    _pair(b, "wrist_{side}", "elbow_{side}", wrist, (0.055 * s, 0.045 * s))
    _pair(b, "hand_{side}", "wrist_{side}", hand, (0.045 * s, 0.05 * s))


def bird_skeleton() -> Skeleton:
    """An eagle in flight: level body, wings spread along z, fanned tail."""
    b = SkeletonBuilder("pelvis", (-0.3, 0.0, 0.0))
    b.bone("chest", "pelvis", (0.25, 0.03, 0.0), (0.19, 0.22))
    b.bone("neck", "chest", (0.52, 0.1, 0.0), (0.15, 0.1))
    b.bone("head", "neck", (0.7, 0.12, 0.0), (0.1, 0.115))
    b.bone("snout", "head", (0.88, 0.06, 0.0), (0.06, 0.03))
    b.bone("tail_tip", "pelvis", (-0.85, 0.02, 0.0), (0.13, 0.2), flat_normal=Y, flatness=0.25)
    _wings(b, "chest", (0.22, 0.1, 0.14), (0.16, 0.12, 0.6), (0.1, 0.12, 1.0),
           (-0.08, 0.1, 1.38), scale=1.0)
    return b.build()


def quadruped_skeleton() -> Skeleton:
    """A horse: barrel body, long neck and head, four legs, a short tail."""
    b = SkeletonBuilder("pelvis", (-0.55, 1.0, 0.0))
    b.bone("chest", "pelvis", (0.45, 1.05, 0.0), (0.27, 0.29))
    b.bone("neck", "chest", (0.8, 1.5, 0.0), (0.2, 0.13))
    b.bone("head", "neck", (0.95, 1.62, 0.0), (0.13, 0.12))
    b.bone("snout", "head", (1.25, 1.3, 0.0), (0.12, 0.085))
    b.bone("tail_base", "pelvis", (-0.85, 1.08, 0.0), (0.07, 0.06))
    b.bone("tail_tip", "tail_base", (-1.2, 0.75, 0.0), (0.06, 0.04))
    _quadruped_legs(b, "chest", "pelvis", front_x=0.45, hind_x=-0.55, height=1.0,
                    width=0.2, scale=1.0)
    return b.build()


def biped_skeleton() -> Skeleton:
    """A warrior standing upright, arms out and down, facing +x."""
    b = SkeletonBuilder("pelvis", (0.0, 1.0, 0.0))
    b.bone("chest", "pelvis", (0.0, 1.45, 0.0), (0.16, 0.2), flat_normal=X, flatness=0.7)
    b.bone("neck", "chest", (0.0, 1.62, 0.0), (0.065, 0.065))
    b.bone("head", "neck", (0.0, 1.8, 0.0), (0.07, 0.13))
    _arms(b, "chest", (0.0, 1.55, 0.2), (0.0, 1.3, 0.42), (0.02, 1.08, 0.62),
          (0.03, 0.98, 0.7), scale=1.0)
    _pair(b, "hip_{side}", "pelvis", (0.0, 0.95, 0.16), (0.1, 0.1))
    _pair(b, "knee_{side}", "hip_{side}", (0.03, 0.52, 0.17), (0.1, 0.07))
    _pair(b, "ankle_{side}", "knee_{side}", (0.0, 0.1, 0.17), (0.065, 0.05))
    _pair(b, "foot_{side}", "ankle_{side}", (0.16, 0.04, 0.17), (0.05, 0.045))
    return b.build()


def lizard_skeleton() -> Skeleton:
    """A lizard: low flat body, sprawled legs, a long tapering tail."""
    b = SkeletonBuilder("pelvis", (-0.3, 0.25, 0.0))
    b.bone("chest", "pelvis", (0.35, 0.26, 0.0), (0.14, 0.15), flat_normal=Y, flatness=0.75)
    b.bone("neck", "chest", (0.6, 0.28, 0.0), (0.1, 0.085), flat_normal=Y, flatness=0.8)
    b.bone("head", "neck", (0.88, 0.27, 0.0), (0.09, 0.05), flat_normal=Y, flatness=0.7)
    b.bone("tail_base", "pelvis", (-0.75, 0.24, 0.0), (0.13, 0.085), flat_normal=Y, flatness=0.8)
    b.bone("tail_mid", "tail_base", (-1.2, 0.22, 0.0), (0.085, 0.06))
    b.bone("tail_end", "tail_mid", (-1.6, 0.2, 0.0), (0.06, 0.045))
    b.bone("tail_tip", "tail_end", (-1.95, 0.19, 0.0), (0.045, 0.035))
    _pair(b, "hip_front_{side}", "chest", (0.32, 0.22, 0.1), (0.055, 0.055))
    _pair(b, "knee_front_{side}", "hip_front_{side}", (0.38, 0.22, 0.32), (0.055, 0.045))
    _pair(b, "foot_front_{side}", "knee_front_{side}", (0.45, 0.04, 0.38), (0.045, 0.045))
    _pair(b, "hip_back_{side}", "pelvis", (-0.3, 0.22, 0.1), (0.06, 0.06))
    _pair(b, "knee_back_{side}", "hip_back_{side}", (-0.3, 0.22, 0.34), (0.065, 0.05))
    _pair(b, "foot_back_{side}", "knee_back_{side}", (-0.22, 0.04, 0.4), (0.05, 0.045))
    return b.build()


def monster_skeleton() -> Skeleton:
    """The celestial monster of Fig. 1: a horse's body and legs, an upright torso
    with two arms and a head in front, eagle wings on the back, a tail."""
    b = SkeletonBuilder("pelvis", (-0.6, 1.05, 0.0))
    b.bone("chest", "pelvis", (0.45, 1.1, 0.0), (0.3, 0.32))
    b.bone("torso", "chest", (0.62, 1.75, 0.0), (0.26, 0.24), flat_normal=X, flatness=0.8)
    b.bone("neck", "torso", (0.66, 2.02, 0.0), (0.1, 0.09))
    b.bone("head", "neck", (0.7, 2.22, 0.0), (0.1, 0.15))
    _arms(b, "torso", (0.62, 1.88, 0.26), (0.62, 1.62, 0.5), (0.65, 1.4, 0.72),
          (0.66, 1.3, 0.8), scale=1.2)
    _wings(b, "chest", (0.1, 1.42, 0.18), (0.0, 1.55, 0.65), (-0.1, 1.62, 1.1),
           (-0.3, 1.62, 1.5), scale=1.15)
    b.bone("tail_base", "pelvis", (-0.95, 1.12, 0.0), (0.11, 0.09))
    b.bone("tail_mid", "tail_base", (-1.35, 0.98, 0.0), (0.09, 0.065))
    b.bone("tail_tip", "tail_mid", (-1.7, 0.8, 0.0), (0.065, 0.045))
    _quadruped_legs(b, "chest", "pelvis", front_x=0.45, hind_x=-0.6, height=1.05,
                    width=0.21, scale=1.08)
    return b.build()


def head_skeleton() -> Skeleton:
    """A head on a neck, facing +x: skull, jaw and chin, nose, brow ridges.

    The joints only shape the surface; the head's expressions are regional
    displacements, not skeleton motions."""
    b = SkeletonBuilder("neck", (-0.05, -0.75, 0.0))
    b.bone("skull", "neck", (0.0, 0.05, 0.0), (0.2, 0.5))
    b.bone("chin", "skull", (0.3, -0.4, 0.0), (0.38, 0.15))
    b.bone("nose_root", "skull", (0.38, 0.02, 0.0), (0.08, 0.07))
    b.bone("nose", "nose_root", (0.56, -0.1, 0.0), (0.07, 0.05))
    _pair(b, "brow_{side}", "skull", (0.4, 0.17, 0.17), (0.06, 0.07))
    return b.build()


# --------------------------------------------------------------------------
# Landmarks: (joint, direction); the point is the joint moved by its body
# radius along the direction (or the joint itself for a zero direction), and
# the landmark is the surface vertex nearest that point.


def _paired_landmarks(name: str, joint: str, direction) -> dict[str, tuple[str, tuple]]:
    return {name.format(side=side): (joint.format(side=side),
                                     tuple(np.multiply(direction, (1.0, 1.0, sign))))
            for side, sign in SIDES}


def _landmarks(*groups: dict) -> dict[str, tuple[str, tuple]]:
    merged: dict = {}
    for group in groups:
        merged.update(group)
    return merged


_TRUNK = {"head_top": ("head", (0, 1, 0)), "snout": ("snout", (1, 0, 0)),
          "neck": ("neck", (0, 1, 0)), "belly": ("pelvis", (0.3, -1, 0)),
          "back": ("pelvis", (0.3, 1, 0)), "tail_tip": ("tail_tip", (-1, 0, 0))}
# Upright, the front is +x: not the quadrupeds' belly and back, so other names.
_UPRIGHT_TRUNK = {"head_top": ("head", (0, 1, 0)), "neck": ("neck", (-1, 0, 0)),
                  "stomach": ("pelvis", (1, 0.3, 0)), "lower_back": ("pelvis", (-1, 0.3, 0)),
                  "chest": ("chest", (1, 0, 0))}
_WING_LANDMARKS = _landmarks(
    _paired_landmarks("wing_root_{side}", "wing_root_{side}", (0, 1, 0)),
    _paired_landmarks("wing_elbow_{side}", "wing_elbow_{side}", (1, 0, 0)),
    _paired_landmarks("wing_wrist_{side}", "wing_wrist_{side}", (1, 0, 0)),
    _paired_landmarks("wing_tip_{side}", "wing_tip_{side}", (-0.4, 0, 1)),
)
_ARM_LANDMARKS = _landmarks(
    _paired_landmarks("shoulder_{side}", "shoulder_{side}", (0, 1, 0)),
    _paired_landmarks("elbow_{side}", "elbow_{side}", (-1, 0, 0)),
    _paired_landmarks("hand_{side}", "hand_{side}", (0, -1, 0.5)),
)
_LEG_LANDMARKS = _landmarks(*(
    _paired_landmarks(f"{joint}_{end}_{{side}}", f"{joint}_{end}_{{side}}", direction)
    for end in ("front", "back")
    for joint, direction in (("hip", (0, 0, 1)), ("knee", (1, 0, 0)),
                             ("ankle", (-1, 0, 0)), ("foot", (0, -1, 0)))
))
_LIZARD_LEG_LANDMARKS = {name: spec for name, spec in _LEG_LANDMARKS.items()
                         if not name.startswith("ankle")}
_BIPED_LEG_LANDMARKS = _landmarks(
    _paired_landmarks("hip_{side}", "hip_{side}", (0, 0, 1)),
    _paired_landmarks("knee_{side}", "knee_{side}", (1, 0, 0)),
    _paired_landmarks("ankle_{side}", "ankle_{side}", (-1, 0, 0)),
    _paired_landmarks("foot_{side}", "foot_{side}", (1, -1, 0)),
)
_FACE_LANDMARKS = _landmarks(
    {"head_top": ("skull", (0, 1, 0)), "back_of_head": ("skull", (-1, 0, 0)),
     "chin": ("chin", (1, -1, 0)), "nose_tip": ("nose", (1, 0, 0)),
     "neck": ("neck", (1, 0, 0))},
    _paired_landmarks("brow_{side}", "brow_{side}", (1, 0.6, 0)),
    _paired_landmarks("eye_{side}", "skull", (0.85, 0.05, 0.5)),
    _paired_landmarks("mouth_{side}", "skull", (0.78, -0.55, 0.3)),
    _paired_landmarks("cheek_{side}", "skull", (0.6, -0.25, 0.75)),
    _paired_landmarks("ear_{side}", "skull", (0, 0, 1)),
)


# --------------------------------------------------------------------------
# Motions: functions of a rig and a frame count returning (k, n, 3) frames.


@dataclass(frozen=True, eq=False)
class Rig:
    """What a motion needs: the rest mesh, its skeleton and skin, and landmark positions.

    Attributes
    ----------
    skeleton : Skeleton with j joints
    vertices : (n, 3) float64 array, the reference mesh's vertices
    skin : Skin over the n vertices
    landmarks : dict str -> int, vertex of each landmark
    """

    skeleton: Skeleton
    vertices: np.ndarray
    skin: Skin
    landmarks: dict


def loop_phases(frames: int) -> np.ndarray:
    """Phase of every frame of one loop: 2 pi f / frames, so frame ``frames`` would be frame 0.

    Returns
    -------
    (frames,) float64 array in [0, 2 pi)
    """
    return 2.0 * np.pi * np.arange(frames) / frames


def posed_frames(rig: Rig, frames: int, channels: list[tuple[str, np.ndarray, np.ndarray]],
                 root_offsets: np.ndarray | None = None,
                 scales: dict[str, np.ndarray] | None = None) -> np.ndarray:
    """Skinned frames of a pose given as rotation channels on named joints.

    Parameters
    ----------
    rig : Rig
    frames : int, k
    channels : list of (joint name, axis (3,), angles (k,)), see
        :func:`animsynth.nodes.kernels.skeleton.joint_rotations`
    root_offsets : (k, 3) float array or None, translation of the whole skeleton
    scales : dict joint name -> (k, 2) float array or None, (along, across) bone scales

    Returns
    -------
    (k, n, 3) float64 array
    """
    skeleton = rig.skeleton
    k = frames
    rotations = joint_rotations(k, skeleton.n_joints, [
        (skeleton.index(name), np.asarray(axis, dtype=float), angles)
        for name, axis, angles in channels])
    bone_scales = None
    if scales:
        bone_scales = np.ones((k, skeleton.n_joints, 2))
        for name, value in scales.items():
            bone_scales[:, skeleton.index(name)] = value
    transforms = bone_transforms(skeleton, rotations, root_offsets, bone_scales)
    return skinned_vertices(rig.vertices, rig.skin, transforms)


def _mirrored(name: str, axis, left_angles: np.ndarray, mirror_angles: bool = True) -> list:
    """Channels for a left bone and its right mirror; about an axis in the x-y plane
    the mirrored rotation has the opposite angle."""
    sign = -1.0 if mirror_angles else 1.0
    return [(name.format(side="left"), axis, left_angles),
            (name.format(side="right"), axis, sign * left_angles)]


def _radius(rig: Rig, joint: str) -> float:
    return float(joint_radii(rig.skeleton)[rig.skeleton.index(joint)])


def bird_flap(rig: Rig, frames: int) -> np.ndarray:
    """Wings beat about the body's long axis, tips lagging and curling; the body bobs."""
    t = loop_phases(frames)
    beat = np.sin(t)
    bob = np.outer(-0.25 * _radius(rig, "chest") * beat, Y)
    return posed_frames(rig, frames, [
        *_mirrored("wing_elbow_{side}", X, -0.7 * beat),
        *_mirrored("wing_wrist_{side}", X, -0.15 * beat),
        *_mirrored("wing_tip_{side}", X, -0.2 * beat),
        ("tail_tip", Z, 0.08 * beat),
    ], root_offsets=bob)


def _stride(t: np.ndarray, lead: float) -> tuple[np.ndarray, np.ndarray]:
    """Swing angle (forward positive) and lift in [0, 1] of a leg whose cycle leads by ``lead``."""
    phase = t - 2.0 * np.pi * lead
    return np.sin(phase), ((1.0 + np.cos(phase)) / 2.0) ** 2


def quadruped_gallop(rig: Rig, frames: int) -> np.ndarray:
    """A transverse gallop: legs swing in the order front left, front right, hind left,
    hind right; lifted legs fold; the body rocks and bobs, the neck nods."""
    t = loop_phases(frames)
    channels = []
    for side, front_lead, back_lead in (("left", 0.0, 0.5), ("right", 0.1, 0.6)):
        swing, lift = _stride(t, front_lead)
        channels += [(f"knee_front_{side}", Z, 0.45 * swing),
                     (f"ankle_front_{side}", Z, -1.0 * lift),
                     (f"foot_front_{side}", Z, 0.4 * lift)]
        swing, lift = _stride(t, back_lead)
        channels += [(f"knee_back_{side}", Z, 0.4 * swing),
                     (f"ankle_back_{side}", Z, -0.4 * lift),
                     (f"foot_back_{side}", Z, 0.8 * lift)]
    channels += [("pelvis", Z, 0.06 * np.sin(t)), ("neck", Z, -0.12 * np.sin(t + 0.5)),
                 ("tail_base", Z, 0.2 * np.sin(t))]
    bob = np.outer(0.15 * _radius(rig, "chest") * np.sin(2.0 * t), Y)
    return posed_frames(rig, frames, channels, root_offsets=bob)


def quadruped_morph(rig: Rig, frames: int) -> np.ndarray:
    """The quadruped changes shape once, smoothly (Fig. 10's morph sequence): the
    neck grows 60% longer, the body 30% thicker, the legs 15% longer."""
    u = np.arange(frames) / max(frames - 1, 1)
    grow = u * u * (3.0 - 2.0 * u)
    ones = np.ones(frames)
    neck = np.stack([1.0 + 0.6 * grow, ones], axis=1)
    body = np.stack([ones, 1.0 + 0.3 * grow], axis=1)
    legs = np.stack([1.0 + 0.15 * grow, ones], axis=1)
    scales = {"neck": neck, "head": neck, "chest": body}
    for name in rig.skeleton.names:
        if name.startswith(("knee_", "ankle_", "foot_")):
            scales[name] = legs
    return posed_frames(rig, frames, [], scales=scales)


def biped_wave(rig: Rig, frames: int) -> np.ndarray:
    """Both arms rise overhead and back down, the forearms waving three times."""
    t = loop_phases(frames)
    raised = (1.0 - np.cos(t)) / 2.0
    return posed_frames(rig, frames, [
        *_mirrored("elbow_{side}", X, -1.5 * raised),
        *_mirrored("wrist_{side}", X, -0.6 * raised * np.sin(3.0 * t)),
        ("chest", Y, 0.08 * np.sin(t)),
    ])


def lizard_tail_swing(rig: Rig, frames: int) -> np.ndarray:
    """A wave travels down the tail, side to side, growing toward the tip."""
    t = loop_phases(frames)
    return posed_frames(rig, frames, [
        (name, Y, amplitude * np.sin(t - 0.7 * i))
        for i, (name, amplitude) in enumerate(
            (("tail_base", 0.25), ("tail_mid", 0.3), ("tail_end", 0.35), ("tail_tip", 0.4)))
    ])


def monster_breathe(rig: Rig, frames: int) -> np.ndarray:
    """Chest and torso swell and relax; the head lifts a little on each breath."""
    t = loop_phases(frames)
    breath = (1.0 - np.cos(t)) / 2.0
    swell = np.stack([np.ones(frames), 1.0 + 0.08 * breath], axis=1)
    return posed_frames(rig, frames, [("neck", Z, 0.1 * breath), ("torso", Z, 0.04 * breath)],
                        scales={"chest": swell, "torso": swell})


def monster_stomp(rig: Rig, frames: int) -> np.ndarray:
    """The front legs rise in turn and stomp down; the front of the body lifts with them."""
    t = loop_phases(frames)
    lifts = {"left": np.maximum(np.sin(t), 0.0) ** 2, "right": np.maximum(-np.sin(t), 0.0) ** 2}
    channels = []
    for side, lift in lifts.items():
        channels += [(f"knee_front_{side}", Z, 0.6 * lift),
                     (f"ankle_front_{side}", Z, -1.1 * lift),
                     (f"foot_front_{side}", Z, 0.3 * lift)]
    # The body pitches up about the hind hips; the hind legs turn back by as
    # much, so the hind feet stay planted.
    pitch = 0.07 * (lifts["left"] + lifts["right"])
    channels += [("pelvis", Z, pitch), *_mirrored("knee_back_{side}", Z, -pitch, False),
                 ("torso", Z, -1.5 * pitch), ("tail_base", Z, -2.0 * pitch)]
    return posed_frames(rig, frames, channels)


def regional_frames(vertices: np.ndarray, centers: np.ndarray, radii: np.ndarray,
                    displacements: np.ndarray, envelopes: np.ndarray) -> np.ndarray:
    """Frames of smooth regional displacements: no part moves rigidly.

    Vertex x moves by ``sum_r envelopes[f, r] * w_r(x) * displacements[r]``
    with the compactly supported fall-off ``w_r(x) = (1 - (|x - c_r| / radius_r)^2)^3``
    (1 at the center, 0 with zero slope and curvature at the radius).

    Parameters
    ----------
    vertices : (n, 3) float array
    centers : (r, 3) float array
    radii : (r,) float array > 0
    displacements : (r, 3) float array, each region's displacement at full strength
    envelopes : (k, r) float array, each region's strength in each frame

    Returns
    -------
    (k, n, 3) float64 array
    """
    distances = np.linalg.norm(vertices[:, None, :] - centers[None], axis=2) / radii
    falloff = np.maximum(1.0 - distances**2, 0.0) ** 3
    return vertices[None] + np.einsum("fr,nr,rk->fnk", envelopes, falloff, displacements)


def _expression(rig: Rig, frames: int, regions: list[tuple[str, float, tuple]],
                envelope: np.ndarray) -> np.ndarray:
    """Regions (landmark, radius and displacement in skull radii) driven by one envelope."""
    skull = _radius(rig, "skull")
    centers = np.array([rig.vertices[rig.landmarks[name]] for name, _, _ in regions])
    radii = np.array([radius * skull for _, radius, _ in regions])
    displacements = np.array([np.multiply(move, skull) for _, _, move in regions])
    return regional_frames(rig.vertices, centers, radii, displacements,
                           np.repeat(envelope[:, None], len(regions), axis=1))


def head_smile(rig: Rig, frames: int) -> np.ndarray:
    """The mouth corners pull up, back and outward, and relax."""
    raise_ = (1.0 - np.cos(loop_phases(frames))) / 2.0
    return _expression(rig, frames, [("mouth_left", 0.45, (-0.05, 0.12, 0.06)),
                                     ("mouth_right", 0.45, (-0.05, 0.12, -0.06))], raise_)


def head_brow_raise(rig: Rig, frames: int) -> np.ndarray:
    """Both brows lift twice."""
    lift = (1.0 - np.cos(2.0 * loop_phases(frames))) / 2.0
    return _expression(rig, frames, [("brow_left", 0.4, (0.0, 0.12, 0.0)),
                                     ("brow_right", 0.4, (0.0, 0.12, 0.0))], lift)


def head_talk(rig: Rig, frames: int) -> np.ndarray:
    """The chin drops and closes three times, as in speech."""
    open_ = (1.0 - np.cos(3.0 * loop_phases(frames))) / 2.0
    return _expression(rig, frames, [("chin", 0.7, (0.0, -0.12, 0.0))], open_)


# --------------------------------------------------------------------------
# The catalog of kinds.


@dataclass(frozen=True)
class Kind:
    """A kind of creature: its skeleton, landmarks and motions (the first is its default)."""

    skeleton: Callable[[], Skeleton]
    landmarks: dict
    motions: dict


KINDS = {
    "bird": Kind(bird_skeleton, _landmarks(_TRUNK, _WING_LANDMARKS), {"flap": bird_flap}),
    "quadruped": Kind(quadruped_skeleton, _landmarks(_TRUNK, _LEG_LANDMARKS),
                      {"gallop": quadruped_gallop, "morph": quadruped_morph}),
    "biped": Kind(biped_skeleton,
                  _landmarks(_UPRIGHT_TRUNK, _ARM_LANDMARKS, _BIPED_LEG_LANDMARKS),
                  {"wave": biped_wave}),
    "lizard": Kind(lizard_skeleton,
                   _landmarks({**_TRUNK, "snout": ("head", (1, 0, 0))}, _LIZARD_LEG_LANDMARKS),
                   {"tail_swing": lizard_tail_swing}),
    "monster": Kind(monster_skeleton,
                    _landmarks({k: v for k, v in _TRUNK.items() if k != "snout"},
                               {"neck": ("neck", (-1, 0, 0)), "chest": ("torso", (1, 0, 0))},
                               _ARM_LANDMARKS, _WING_LANDMARKS, _LEG_LANDMARKS),
                    {"breathe": monster_breathe, "stomp": monster_stomp}),
    "head": Kind(head_skeleton, _FACE_LANDMARKS,
                 {"smile": head_smile, "brow_raise": head_brow_raise, "talk": head_talk}),
}
STARTS_AT_REST = {"flap", "morph", "wave", "breathe", "stomp", "smile", "brow_raise", "talk"}
MOTIONS = ("default", "rest", *sorted({m for kind in KINDS.values() for m in kind.motions}))


def _kind(kind: str) -> Kind:
    if kind not in KINDS:
        raise InvalidInput(f"unknown creature kind {kind!r}; use one of {sorted(KINDS)}")
    return KINDS[kind]


def creature_skeleton(kind: str, seed: int = 0, size: float = 1.0, girth: float = 1.0,
                      variation: float = 0.08) -> Skeleton:
    """The skeleton of a creature, its proportions varied by a seed.

    Each bone's length and radii are scaled by ``1 + variation * u`` with
    ``u`` uniform in [-1, 1], drawn once per bone and its mirror (so the
    creature stays symmetric); then radii by ``girth`` and everything by ``size``.

    Parameters
    ----------
    kind : one of ``KINDS``
    seed : int >= 0
    size : float > 0, overall scale
    girth : float > 0, radius multiplier
    variation : float in [0, 0.2], relative spread of the proportions

    Returns
    -------
    Skeleton
    """
    base = _kind(kind).skeleton()
    rng = np.random.default_rng(seed)
    groups = [name.removesuffix("_left").removesuffix("_right") for name in base.names]
    unique = list(dict.fromkeys(groups))
    draws = dict(zip(unique, rng.uniform(-1.0, 1.0, size=(len(unique), 2))))
    factors = 1.0 + variation * np.array([draws[g] for g in groups])
    factors[0] = 1.0  # the root stays where it is
    return resized_skeleton(base, size * factors[:, 0], size * girth * factors[:, 1])


def creature_mesh(skeleton: Skeleton, triangles: int) -> Mesh:
    """The closed, outward-oriented genus-0 surface around a skeleton.

    Parameters
    ----------
    skeleton : Skeleton
    triangles : int, the face count to aim for

    Returns
    -------
    Mesh
    """
    vertices, faces = cone_surface(skeleton_cones(skeleton), triangles)
    return Mesh(vertices, faces)


def landmark_vertices(skeleton: Skeleton, vertices: np.ndarray,
                      specs: dict[str, tuple[str, tuple]]) -> dict[str, int]:
    """Named surface vertices nearest to points beside skeleton joints.

    Parameters
    ----------
    skeleton : Skeleton
    vertices : (n, 3) float array
    specs : dict name -> (joint, direction (3,)): the point is the joint
        moved by its body radius along the unit direction (the joint itself
        for a zero direction)

    Returns
    -------
    dict name -> int vertex index, in the order of ``specs``
    """
    radii = joint_radii(skeleton)
    points = []
    for joint, direction in specs.values():
        i = skeleton.index(joint)
        direction = np.asarray(direction, dtype=np.float64)
        norm = np.linalg.norm(direction)
        step = direction / norm * radii[i] if norm > 0 else 0.0
        points.append(skeleton.positions[i] + step)
    squared = ((np.array(points)[:, None, :] - vertices[None]) ** 2).sum(axis=2)
    return {name: int(v) for name, v in zip(specs, np.argmin(squared, axis=1))}


def creature_landmarks(kind: str, skeleton: Skeleton, mesh: Mesh) -> dict[str, int]:
    """The landmarks of a creature of ``kind`` on its mesh: name -> vertex index."""
    return landmark_vertices(skeleton, mesh.vertices, _kind(kind).landmarks)


def motion_names(kind: str) -> tuple[str, ...]:
    """The motions a kind has: "rest", then its own (the first is its default)."""
    return ("rest", *_kind(kind).motions)


def creature_frames(kind: str, motion: str, skeleton: Skeleton, mesh: Mesh,
                    landmarks: dict[str, int], frames: int) -> np.ndarray:
    """Vertex positions of a creature's motion.

    Parameters
    ----------
    kind : one of ``KINDS``
    motion : one of :func:`motion_names` of the kind, or "default" for its first own motion
    skeleton, mesh, landmarks : the creature, from the functions above
    frames : int >= 1

    Returns
    -------
    (frames, n, 3) float64 array; "rest" repeats the reference
    """
    motions = _kind(kind).motions
    if motion == "default":
        motion = next(iter(motions))
    if motion == "rest":
        return np.repeat(mesh.vertices[None], frames, axis=0)
    if motion not in motions:
        raise InvalidInput(f"a {kind} has no motion {motion!r}; "
                           f"use one of {list(motion_names(kind))} or 'default'")
    rig = Rig(skeleton, mesh.vertices, skinning_weights(mesh.vertices, skeleton), landmarks)
    return motions[motion](rig, frames)


def landmark_markers(source: dict[str, int], target: dict[str, int],
                     names: list[str] | None = None) -> np.ndarray:
    """Marker pairs (source vertex, target vertex) of the landmarks both creatures have.

    On a coarse mesh two nearby landmarks can land on one vertex; a pair
    whose source or target vertex an earlier pair already uses is left out,
    since one vertex cannot be pulled to two places.

    Parameters
    ----------
    source, target : dict name -> int vertex index
    names : list of str or None, the landmarks to use (default: every shared name)

    Returns
    -------
    (p, 2) int64 array, rows in the order of ``names`` (default: sorted names)

    Raises
    ------
    InvalidInput
        a requested name missing on either side, or no shared names.
    """
    if names is None:
        names = sorted(set(source) & set(target))
        if not names:
            raise InvalidInput("the two creatures share no landmark names; source has "
                               f"{sorted(source)}, target has {sorted(target)}")
    for side, marks in (("source", source), ("target", target)):
        missing = [n for n in names if n not in marks]
        if missing:
            raise InvalidInput(f"landmarks {missing} are not on the {side} creature; "
                               f"it has {sorted(marks)}")
    pairs, used_source, used_target = [], set(), set()
    for name in names:
        s, t = int(source[name]), int(target[name])
        if s not in used_source and t not in used_target:
            pairs.append((s, t))
            used_source.add(s)
            used_target.add(t)
    return np.array(pairs, dtype=np.int64).reshape(-1, 2)


# --------------------------------------------------------------------------
# Nodes.


MAX_POSITION_VALUES = 250_000_000
