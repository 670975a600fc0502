"""A mocap take ready for sensor synthesis and training: 60 Hz, joint set, metres.

Loading goes BVH -> Motion (any skeleton) -> resampled to 60 Hz -> projected onto the fixed
joint set by a joint map -> units converted to metres -> rotations mapped into the canonical
T-pose space (``skeleton.canonical``). Everything downstream (virtual sensors, database, model,
evaluation) works on :class:`Take`, so takes of any skeleton mix.
"""

from __future__ import annotations

import hashlib
import os
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from ..errors import BVHError
from ..skeleton.jointset import (
    JOINTS_18,
    JointSet,
    Pose,
    detect_joint_map,
    extract_pose,
    skeleton_for_jointset,
)
from ..skeleton.canonical import CanonicalError, canonical_skeleton, to_canonical, with_rest_offsets
from ..skeleton.kinematics import Motion, Skeleton, forward_kinematics, load_motion, resample

RATE_HZ = 60.0
#: A take is motion capture: at least 10 frames a second (resampling slower clips to 60 Hz
#: would invent most of the motion, and multiplies the work by up to 3600 for a small file) ...
MAX_TAKE_FRAME_TIME_S = 0.1
#: ... lasting at most an hour (synthesis costs ~0.2 s and ~1 MB per second of take) ...
MAX_TAKE_S = 3600.0
#: ... and at least this many frames at 60 Hz (the sensor physics differentiates twice).
MIN_TAKE_FRAMES = 4


def units_to_metres(skeleton: Skeleton) -> float:
    """Scale of a joint-set skeleton's units, judged from its leg length (knee to ankle + hip
    to knee). An adult leg is 0.7-1.0 m: 60-120 units means centimetres, 0.6-1.2 metres, 24-48
    inches (some CMU conversions); anything else is scaled to a 0.85 m leg."""
    names = list(skeleton.names)
    leg = float(np.linalg.norm(skeleton.offsets[names.index("LowerLeg_L")])
                + np.linalg.norm(skeleton.offsets[names.index("Foot_L")]))
    for lo, hi, scale in ((60.0, 120.0, 0.01), (0.6, 1.2, 1.0), (24.0, 48.0, 0.0254)):
        if lo <= leg <= hi:
            return scale
    return 0.85 / leg if leg > 0 else 0.01


def file_sha256(path: str | os.PathLike[str]) -> str:
    """Hex SHA-256 of a file, recorded in databases and models for provenance."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


@dataclass
class Take:
    """One mocap clip at 60 Hz in the joint set, in metres.

    Attributes
    ----------
    pose : Pose
        Canonical local rotations (n_frames, n_joints, 4) and root position in metres.
    skeleton : Skeleton
        The joint set's canonical skeleton (the source's bone offsets in the canonical frames,
        rest = T-pose), metres.
    source_skeleton : Skeleton or None
        The joint-set skeleton of the source file with its rest offsets (to go back to the
        source's own rotations with ``canonical.from_canonical``).
    """

    name: str
    source: str
    sha256: str
    pose: Pose
    skeleton: Skeleton
    source_skeleton: Skeleton | None = None

    @property
    def n_frames(self) -> int:
        return self.pose.n_frames

    @property
    def rate_hz(self) -> float:
        return 1.0 / self.pose.frame_time_s

    @property
    def times(self) -> NDArray[np.float64]:
        return np.arange(self.n_frames, dtype=np.float64) * self.pose.frame_time_s

    def global_pose(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Joint positions (m) and orientations from forward kinematics."""
        return forward_kinematics(self.skeleton, self.pose.root_position,
                                  self.pose.local_rotations)

    def with_pose(self, pose: Pose, suffix: str = "") -> Take:
        return replace(self, pose=pose, name=self.name + suffix)


def load_take(path: str | os.PathLike[str], rate_hz: float = RATE_HZ,
              jointset: JointSet = JOINTS_18) -> Take:
    """Read a BVH clip of any common skeleton as a 60 Hz canonical take in the joint set."""
    path = Path(path)
    motion = load_motion(path)
    return take_from_motion(motion, path.stem, str(path), file_sha256(path), rate_hz, jointset)


def take_from_motion(motion: Motion, name: str, source: str, sha256: str,
                     rate_hz: float = RATE_HZ, jointset: JointSet = JOINTS_18) -> Take:
    """:func:`load_take` of a motion already in memory (``source`` names it in errors)."""
    joint_map = detect_joint_map(motion.skeleton, jointset)
    ft = motion.frame_time_s
    if ft > MAX_TAKE_FRAME_TIME_S:
        raise BVHError(f"Frame Time {ft:g} s: a take needs motion capture at "
                       f"{1 / MAX_TAKE_FRAME_TIME_S:g} frames/s or more", source, 0)
    duration = (motion.n_frames - 1) * ft
    if duration > MAX_TAKE_S:
        raise BVHError(f"the clip lasts {duration:.0f} s, more than a take may "
                       f"({MAX_TAKE_S:.0f} s): split it", source, 0)
    if motion.n_frames < 2 or duration * rate_hz + 1 < MIN_TAKE_FRAMES:
        raise BVHError(f"{motion.n_frames} frame(s) over {duration:.3f} s: a take needs at "
                       f"least {MIN_TAKE_FRAMES} frames at {rate_hz:g} Hz", source, 0)
    motion60 = resample(motion, rate_hz)
    pose = extract_pose(motion60, joint_map)
    trans = motion.translations() if motion.local_translations is not None else None
    src_offsets = trans.mean(axis=0) if trans is not None else None
    sk = skeleton_for_jointset(motion.skeleton, joint_map, src_offsets)
    bones = np.linalg.norm(sk.offsets, axis=1)
    if not np.isfinite(bones).all() or np.count_nonzero(bones > 1e-9) < len(bones) // 2:
        raise BVHError(f"most bones have zero length ({np.count_nonzero(bones <= 1e-9)} of "
                       f"{len(bones)} joints at their parent: OFFSET 0 0 0?), so there are no "
                       f"limbs to put the sensors on", source, 0)
    scale = units_to_metres(sk)
    sk = sk.scaled(scale)
    try:
        src = with_rest_offsets(sk, joint_map.name)
    except CanonicalError as err:
        raise BVHError(f"cannot map the skeleton onto the canonical humanoid: {err}",
                       source, 0) from None
    pose = Pose(pose.jointset, to_canonical(pose.local_rotations, src),
                pose.root_position * scale, pose.frame_time_s)
    return Take(name, source, sha256, pose, canonical_skeleton(src), src)
