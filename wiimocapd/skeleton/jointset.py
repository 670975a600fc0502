"""A pose is a fixed, named joint set: mapping source skeletons (BVH conventions) onto it.

The default ``JOINTS_18`` (18 joints → 72 quaternion numbers, as in the paper's §4.1) is the shared
database's skeleton without ``joint_Root`` (folded into ``Hips``), ``Toes_L/R`` and ``Head``::

    Hips, Spine, Chest, Neck, Shoulder_L, UpperArm_L, LowerArm_L, Hand_L, Shoulder_R, UpperArm_R,
    LowerArm_R, Hand_R, UpperLeg_L, LowerLeg_L, Foot_L, UpperLeg_R, LowerLeg_R, Foot_R

Why ``Head`` is the 19th joint to go, not ``Neck`` or the shoulders: a set with fixed bone offsets
reproduces the source's joint *positions* exactly only if every dropped joint is a leaf (or above
the root). Dropping ``Neck`` or ``Shoulder_*`` makes the child's offset depend on the dropped
joint's rotation every frame (``o_skip + R_skip·o_child``), so position errors would not be zero;
``Head`` is the only single leaf among the 19. With ``Head`` dropped, every mapped joint keeps its
global rotation *and* position, and the head joint position survives as ``Neck``'s End Site. What
is lost is the head's rotation relative to the neck (≈7° mean, 11° max over the walk clip), which
no sensor observes anyway. The root (``Hips``) and the 8 sensor segments are in. ``JOINTS_19`` keeps
``Head`` for consumers that want it.

A ``JointMap`` names, per set joint, one source joint. Source joints between a set joint and its
set parent (or above the set root) are skipped by *composition*: the set's local rotation is the
product of the source local rotations along the chain, so global orientations of mapped joints are
preserved exactly. Global positions are preserved as long as skipped intermediate joints do not
rotate away from their rest rotation (true for leaves, the roots above ``Hips`` and CMU's fixed
``LHipJoint``; approximately for CMU's ``LowerBack``, Daz's ``lButtock``).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from wiimocapd.errors import WiimocapError
from wiimocapd.skeleton import quat
from wiimocapd.skeleton.kinematics import Motion, Skeleton, forward_kinematics

__all__ = [
    "JointMapError",
    "JointSet",
    "JOINTS_18",
    "JOINTS_19",
    "JointMap",
    "CONVENTIONS",
    "make_joint_map",
    "BANDAI_MAP",
    "CMU_MOTIONBUILDER_MAP",
    "CMU_DAZ_MAP",
    "detect_joint_map",
    "Pose",
    "extract_pose",
    "skeleton_for_jointset",
    "pose_to_motion",
    "pose_vectors",
]


class JointMapError(WiimocapError, ValueError):
    """A source skeleton that does not fit a joint map (missing joints or wrong ancestry)."""


@dataclass(frozen=True)
class JointSet:
    """Named joints and their tree: the layout of every pose vector."""

    name: str
    joints: tuple[str, ...]
    parents: tuple[int, ...]
    """Parent index per joint, -1 for the root (joint 0); parents precede children."""

    def __post_init__(self) -> None:
        if len(self.joints) != len(self.parents) or not self.joints:
            raise ValueError("need one parent per joint")
        if len(set(self.joints)) != len(self.joints):
            raise ValueError("joint names must be unique")
        if self.parents[0] != -1 or any(
            not (0 <= p < j) for j, p in enumerate(self.parents) if j > 0
        ):
            raise ValueError(
                "joint 0 must be the only root and every parent must precede its child"
            )

    @property
    def n_joints(self) -> int:
        """Number of joints (18 for ``JOINTS_18``)."""
        return len(self.joints)

    def index(self, name: str) -> int:
        """Index of joint ``name`` in pose arrays."""
        try:
            return self.joints.index(name)
        except ValueError:
            raise KeyError(f"no joint {name!r} in joint set {self.name!r}") from None

    def indices(self, names: tuple[str, ...] | list[str]) -> list[int]:
        """Indices of several joints, in the given order."""
        return [self.index(n) for n in names]


def _jointset(name: str, tree: list[tuple[str, str | None]]) -> JointSet:
    names = tuple(n for n, _ in tree)
    return JointSet(name, names, tuple(-1 if p is None else names.index(p) for _, p in tree))


_TREE_19: list[tuple[str, str | None]] = [
    ("Hips", None),
    ("Spine", "Hips"),
    ("Chest", "Spine"),
    ("Neck", "Chest"),
    ("Head", "Neck"),
    ("Shoulder_L", "Chest"),
    ("UpperArm_L", "Shoulder_L"),
    ("LowerArm_L", "UpperArm_L"),
    ("Hand_L", "LowerArm_L"),
    ("Shoulder_R", "Chest"),
    ("UpperArm_R", "Shoulder_R"),
    ("LowerArm_R", "UpperArm_R"),
    ("Hand_R", "LowerArm_R"),
    ("UpperLeg_L", "Hips"),
    ("LowerLeg_L", "UpperLeg_L"),
    ("Foot_L", "LowerLeg_L"),
    ("UpperLeg_R", "Hips"),
    ("LowerLeg_R", "UpperLeg_R"),
    ("Foot_R", "LowerLeg_R"),
]

JOINTS_19 = _jointset("joints19", _TREE_19)
JOINTS_18 = _jointset("joints18", [jp for jp in _TREE_19 if jp[0] != "Head"])


@dataclass(frozen=True)
class JointMap:
    """Source joint name for every joint of a joint set (skipped source joints get composed)."""

    name: str
    jointset: JointSet
    sources: tuple[str, ...]
    """Source joint name per set joint, in ``jointset.joints`` order."""

    def __post_init__(self) -> None:
        if len(self.sources) != self.jointset.n_joints:
            raise ValueError(f"need {self.jointset.n_joints} source names, got {len(self.sources)}")

    def missing(self, skeleton: Skeleton) -> list[str]:
        """Source joint names this map needs that ``skeleton`` lacks."""
        have = set(skeleton.names)
        return [s for s in self.sources if s not in have]

    def chains(self, skeleton: Skeleton) -> list[list[int]]:
        """Per set joint, the source joints whose local rotations compose into its local rotation.

        For the set root: every source joint from the source root down to the mapped joint. For any
        other joint: the source joints below the set parent's source joint, down to and including
        the mapped joint.

        Returns
        -------
        list of list of int
            Source joint indices, top-down.
        """
        miss = self.missing(skeleton)
        if miss:
            raise JointMapError(
                f"skeleton lacks joints needed by map {self.name!r}: {', '.join(miss)}"
            )
        src = [skeleton.index(s) for s in self.sources]
        out: list[list[int]] = []
        for i, j in enumerate(src):
            up = [j, *skeleton.ancestors(j)]
            p = self.jointset.parents[i]
            if p < 0:
                out.append(up[::-1])
                continue
            stop = src[p]
            if stop not in up[1:]:
                raise JointMapError(
                    f"map {self.name!r}: source joint {self.sources[p]!r} "
                    f"(for {self.jointset.joints[p]}) "
                    f"is not an ancestor of {self.sources[i]!r} (for {self.jointset.joints[i]})"
                )
            out.append(up[: up.index(stop)][::-1])
        return out


_BANDAI_NAMES = {n: n for n, _ in _TREE_19}

_CMU_MB_NAMES = {
    "Hips": "Hips",
    "Spine": "Spine",
    "Chest": "Spine1",
    "Neck": "Neck",
    "Head": "Head",
    "Shoulder_L": "LeftShoulder",
    "UpperArm_L": "LeftArm",
    "LowerArm_L": "LeftForeArm",
    "Hand_L": "LeftHand",
    "Shoulder_R": "RightShoulder",
    "UpperArm_R": "RightArm",
    "LowerArm_R": "RightForeArm",
    "Hand_R": "RightHand",
    "UpperLeg_L": "LeftUpLeg",
    "LowerLeg_L": "LeftLeg",
    "Foot_L": "LeftFoot",
    "UpperLeg_R": "RightUpLeg",
    "LowerLeg_R": "RightLeg",
    "Foot_R": "RightFoot",
}

_CMU_DAZ_NAMES = {
    "Hips": "hip",
    "Spine": "abdomen",
    "Chest": "chest",
    "Neck": "neck",
    "Head": "head",
    "Shoulder_L": "lCollar",
    "UpperArm_L": "lShldr",
    "LowerArm_L": "lForeArm",
    "Hand_L": "lHand",
    "Shoulder_R": "rCollar",
    "UpperArm_R": "rShldr",
    "LowerArm_R": "rForeArm",
    "Hand_R": "rHand",
    "UpperLeg_L": "lThigh",
    "LowerLeg_L": "lShin",
    "Foot_L": "lFoot",
    "UpperLeg_R": "rThigh",
    "LowerLeg_R": "rShin",
    "Foot_R": "rFoot",
}

CONVENTIONS: dict[str, Mapping[str, str]] = {
    "bandai": _BANDAI_NAMES,
    "cmu-motionbuilder": _CMU_MB_NAMES,
    "cmu-daz": _CMU_DAZ_NAMES,
}
"""Set-joint → source-joint names of the known BVH conventions, covering ``JOINTS_19``.

A convention is all a new skeleton needs: ``canonical.with_rest_offsets`` maps its joint-set
skeleton onto the canonical T-pose from its bind pose (or, for ``bandai`` only, whose bind pose is
not a body pose, from the stance and hinges ``canonical.STANCES`` / ``HINGES`` record under the
same name).

``bandai``: the shared database (``joint_Root`` above ``Hips`` and ``Toes_*`` are composed/ignored).
``cmu-motionbuilder``: CMU conversions with MotionBuilder names (``LHipJoint``, ``LowerBack``,
``Neck1``, fingers are composed/ignored when present). ``cmu-daz``: the Daz-friendly conversions
(``lButtock``/``rButtock`` composed, eyes, fingers ignored).
"""


def make_joint_map(name: str, names: Mapping[str, str], jointset: JointSet = JOINTS_18) -> JointMap:
    """A JointMap for ``jointset`` from a set-joint → source-joint name table (extras ignored)."""
    miss = [j for j in jointset.joints if j not in names]
    if miss:
        raise ValueError(f"name table {name!r} has no entry for {', '.join(miss)}")
    return JointMap(name, jointset, tuple(names[j] for j in jointset.joints))


BANDAI_MAP = make_joint_map("bandai", _BANDAI_NAMES)
CMU_MOTIONBUILDER_MAP = make_joint_map("cmu-motionbuilder", _CMU_MB_NAMES)
CMU_DAZ_MAP = make_joint_map("cmu-daz", _CMU_DAZ_NAMES)


def detect_joint_map(skeleton: Skeleton, jointset: JointSet = JOINTS_18) -> JointMap:
    """Pick the convention whose joint names all occur in ``skeleton``.

    Raises
    ------
    JointMapError
        No convention fits; the message lists, per convention, the joints it misses.
    """
    reports = []
    for conv, names in CONVENTIONS.items():
        jm = make_joint_map(conv, names, jointset)
        miss = jm.missing(skeleton)
        if not miss:
            jm.chains(skeleton)  # ancestry check
            return jm
        reports.append(f"{conv} misses {', '.join(miss)}")
    shown = ", ".join(skeleton.names[:30]) + (", ..." if skeleton.n_joints > 30 else "")
    raise JointMapError(
        f"no known joint naming fits this skeleton ({skeleton.n_joints} joints: {shown}); "
        + "; ".join(reports)
    )


@dataclass(eq=False)
class Pose:
    """Poses over time in a fixed joint set: what the model learns and the daemon publishes."""

    jointset: JointSet
    local_rotations: NDArray[np.float64]
    """Shape (n_frames, n_joints, 4), ``[w, x, y, z]``; the root's is its global orientation."""
    root_position: NDArray[np.float64]
    """Shape (n_frames, 3): world position of the root joint (clip units)."""
    frame_time_s: float

    def __post_init__(self) -> None:
        self.local_rotations = np.asarray(self.local_rotations, dtype=np.float64)
        self.root_position = np.asarray(self.root_position, dtype=np.float64)
        n = self.root_position.shape[0]
        if self.root_position.shape != (n, 3):
            raise ValueError(
                f"root_position must have shape (n_frames, 3), got {self.root_position.shape}"
            )
        if self.local_rotations.shape != (n, self.jointset.n_joints, 4):
            raise ValueError(
                f"local_rotations must have shape ({n}, {self.jointset.n_joints}, 4), "
                f"got {self.local_rotations.shape}"
            )

    @property
    def n_frames(self) -> int:
        """Number of frames."""
        return int(self.root_position.shape[0])


def extract_pose(motion: Motion, joint_map: JointMap) -> Pose:
    """Project a source motion onto the map's joint set, composing skipped joints' rotations.

    Parameters
    ----------
    motion : Motion
        Source motion whose skeleton fits ``joint_map``.
    joint_map : JointMap

    Returns
    -------
    Pose
        ``local_rotations`` shape (n_frames, n_set_joints, 4); ``root_position`` is the world
        position of the set root's source joint.
    """
    sk = motion.skeleton
    chains = joint_map.chains(sk)
    lr = motion.local_rotations
    out = np.empty((motion.n_frames, joint_map.jointset.n_joints, 4))
    for i, chain in enumerate(chains):
        q = lr[:, chain[0]]
        for c in chain[1:]:
            q = quat.multiply(q, lr[:, c])
        out[:, i] = q
    root_chain = chains[0]
    pos = motion.root_position.copy()
    if len(root_chain) > 1:
        trans = motion.translations()
        g = lr[:, root_chain[0]]
        for c in root_chain[1:]:
            pos = pos + quat.rotate(g, trans[:, c])
            g = quat.multiply(g, lr[:, c])
    return Pose(joint_map.jointset, out, pos, motion.frame_time_s)


def skeleton_for_jointset(
    skeleton: Skeleton, joint_map: JointMap, source_offsets: ArrayLike | None = None
) -> Skeleton:
    """Skeleton of the joint set from the source's rest pose, so FK works on poses.

    Offsets are rest-pose global position differences expressed in the set parent's rest frame
    (so skipped joints' offsets add up through their rest rotations); rest rotations are the chain
    products. A set leaf's End Site is the source joint's only child joint (e.g. ``Neck`` → the
    source ``Head``, ``Foot`` → ``Toes``) or else its own End Site.

    Parameters
    ----------
    skeleton : Skeleton
        Source skeleton.
    joint_map : JointMap
    source_offsets : array_like, shape (n_source_joints, 3), optional
        Source translations to use instead of ``skeleton.offsets`` (e.g. the mean of a motion's
        per-frame ``local_translations`` when its position channels differ slightly from OFFSET).

    Returns
    -------
    Skeleton
        Joint names and parents of ``joint_map.jointset``.
    """
    js = joint_map.jointset
    chains = joint_map.chains(skeleton)
    src = [c[-1] for c in chains]
    offs = (
        skeleton.offsets if source_offsets is None else np.asarray(source_offsets, dtype=np.float64)
    )
    if offs.shape != skeleton.offsets.shape:
        raise ValueError(
            f"source_offsets must have shape {skeleton.offsets.shape}, got {offs.shape}"
        )
    rest = skeleton.rest_rotations[None]
    gpos, grot = forward_kinematics(skeleton, offs[None, 0], rest, offs[None])
    gpos, grot = gpos[0], grot[0]
    offsets = np.empty((js.n_joints, 3))
    rest_set = np.empty((js.n_joints, 4))
    for i, chain in enumerate(chains):
        p = js.parents[i]
        if p < 0:
            offsets[i] = gpos[src[i]]
        else:
            offsets[i] = quat.rotate(quat.conjugate(grot[src[p]]), gpos[src[i]] - gpos[src[p]])
        q = skeleton.rest_rotations[chain[0]]
        for c in chain[1:]:
            q = quat.multiply(q, skeleton.rest_rotations[c])
        rest_set[i] = q
    ends: list[NDArray[np.float64] | None] = []
    for i in range(js.n_joints):
        if any(p == i for p in js.parents):
            ends.append(None)
            continue
        kids = skeleton.children(src[i])
        if len(kids) == 1:
            ends.append(offs[kids[0]].copy())
        else:
            e = skeleton.end_sites[src[i]]
            ends.append(None if e is None else e.copy())
    return Skeleton(js.joints, js.parents, offsets, rest_set, tuple(ends))


def pose_to_motion(pose: Pose, skeleton: Skeleton) -> Motion:
    """A Motion on the joint-set skeleton (from ``skeleton_for_jointset``), for FK and BVH export.

    Parameters
    ----------
    pose : Pose
    skeleton : Skeleton
        Must have the joint set's names and parents.

    Returns
    -------
    Motion
    """
    if skeleton.names != pose.jointset.joints or skeleton.parents != pose.jointset.parents:
        raise ValueError(f"skeleton does not match joint set {pose.jointset.name!r}")
    return Motion(
        skeleton, pose.frame_time_s, pose.root_position.copy(), pose.local_rotations.copy()
    )


def pose_vectors(local_rotations: ArrayLike, reference: ArrayLike) -> NDArray[np.float64]:
    """Hemisphere-aligned flat pose vectors (the paper's 72 numbers) for averaging, PCA, regression.

    Parameters
    ----------
    local_rotations : array_like, shape (n_frames, n_joints, 4)
    reference : array_like, shape (n_joints, 4)
        Per-joint reference rotation, e.g. ``quat.mean_quaternion(local_rotations)`` over the
        training set or the rest rotations; never the identity for joints near 180°.

    Returns
    -------
    ndarray, shape (n_frames, 4 * n_joints)
    """
    q = np.asarray(local_rotations, dtype=np.float64)
    if q.ndim != 3 or q.shape[-1] != 4:
        raise ValueError(f"local_rotations must have shape (n_frames, n_joints, 4), got {q.shape}")
    return quat.align_hemisphere(q, reference).reshape(q.shape[0], -1)
