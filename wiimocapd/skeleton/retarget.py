"""Canonical poses onto any BVH skeleton: the user's character, or another mocap convention.

A target is a whole BVH hierarchy (:func:`load_target`): its joint map (detected from the names,
``jointset.detect_joint_map``), its joint-set skeleton with rest offsets, and its units. A pose
goes onto it joint by joint (:func:`motion_on_target`): the canonical rotation of each joint-set
joint becomes the target's own (``canonical.from_canonical``) and is given to the target joint
the map names; source joints the map skips (``LHipJoint``, ``lButtock``, fingers, toes ...) stay
at their rest rotation, so the written file has exactly the target's hierarchy and offsets.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from wiimocapd.errors import BVHError
from wiimocapd.skeleton import quat
from wiimocapd.skeleton.bvh import read_bvh
from wiimocapd.skeleton.canonical import CanonicalError, from_canonical, with_rest_offsets
from wiimocapd.skeleton.jointset import (
    JOINTS_18,
    JointMap,
    JointSet,
    Pose,
    detect_joint_map,
    skeleton_for_jointset,
)
from wiimocapd.skeleton.kinematics import Motion, skeleton_from_clip
from wiimocapd.skeleton.skeleton import Skeleton

__all__ = ["Target", "load_target", "target_of", "motion_on_target", "canonical_pose_of"]


@dataclass(frozen=True)
class Target:
    """A skeleton to write poses on."""

    skeleton: Skeleton
    """The whole hierarchy, in its own units."""
    joint_map: JointMap
    jointset_skeleton: Skeleton
    """The joint-set projection in metres, with rest offsets."""
    units_per_metre: float


def target_of(skeleton: Skeleton, jointset: JointSet = JOINTS_18, path: str = "<skeleton>"
              ) -> Target:
    """A target from a whole (source) skeleton; BVHError naming ``path`` if it does not fit."""
    from wiimocapd.synthesis.takes import units_to_metres

    try:
        jm = detect_joint_map(skeleton, jointset)
        js = skeleton_for_jointset(skeleton, jm)
        scale = units_to_metres(js)
        js = with_rest_offsets(js.scaled(scale), jm.name)
    except (CanonicalError, ValueError) as err:
        raise BVHError(f"not a skeleton poses can be written on: {err}", path, 0) from None
    return Target(skeleton, jm, js, 1.0 / scale)


def load_target(path: str | os.PathLike[str], jointset: JointSet = JOINTS_18) -> Target:
    """The skeleton (rest pose and bone lengths) of any BVH file as a target."""
    return target_of(skeleton_from_clip(read_bvh(path)), jointset, os.fspath(path))


def motion_on_target(pose: Pose, target: Target) -> Motion:
    """A canonical pose (root position in metres) as a motion of the whole target hierarchy.

    Returns
    -------
    Motion
        On ``target.skeleton``; local rotations of unmapped joints at rest, root position in the
        target's units (the set root's position less the rest offsets of the joints above it).
    """
    if pose.jointset.joints != target.jointset_skeleton.names:
        raise ValueError(f"pose joint set {pose.jointset.name!r} does not match the target's")
    sk = target.skeleton
    chains = target.joint_map.chains(sk)
    own = from_canonical(pose.local_rotations, target.jointset_skeleton)
    n = pose.n_frames
    lr = np.broadcast_to(sk.rest_rotations, (n, sk.n_joints, 4)).copy()
    for i, chain in enumerate(chains):
        above = quat.identity(())
        for c in chain[:-1]:
            above = quat.multiply(above, sk.rest_rotations[c])
        lr[:, chain[-1]] = quat.multiply(quat.conjugate(above), own[:, i])
    root = pose.root_position * target.units_per_metre
    root_chain = chains[0]
    if len(root_chain) > 1:  # joints above the set root (e.g. Bandai's joint_Root) sit at rest
        g = np.broadcast_to(sk.rest_rotations[root_chain[0]], (n, 4))
        shift = np.zeros((n, 3))
        for c in root_chain[1:]:
            shift = shift + quat.rotate(g, np.broadcast_to(sk.offsets[c], (n, 3)))
            g = quat.multiply(g, lr[:, c])
        root = root - shift
    return Motion(sk, pose.frame_time_s, root, lr)


def canonical_pose_of(motion: Motion, target: Target) -> NDArray[np.float64]:
    """Inverse of :func:`motion_on_target` for the rotations: canonical (n, J, 4)."""
    from wiimocapd.skeleton.canonical import to_canonical
    from wiimocapd.skeleton.jointset import extract_pose

    return to_canonical(extract_pose(motion, target.joint_map).local_rotations,
                        target.jointset_skeleton)
