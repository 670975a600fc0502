"""Skeletons and poses: BVH I/O, quaternions ``[w, x, y, z]``, forward kinematics, 18-joint set.

``skeleton.Skeleton`` is the one skeleton type; ``canonical`` maps any humanoid skeleton onto the
canonical T-pose space every pose is expressed in; ``retarget`` writes poses onto any BVH skeleton.

Pure numpy/scipy; the only file I/O is ``read_bvh``/``write_bvh``/``load_motion``.
"""

from wiimocapd.skeleton import quat
from wiimocapd.skeleton.bvh import BVHClip, BVHJoint, format_bvh, parse_bvh, read_bvh, write_bvh
from wiimocapd.skeleton.jointset import (
    BANDAI_MAP,
    CMU_DAZ_MAP,
    CMU_MOTIONBUILDER_MAP,
    JOINTS_18,
    JOINTS_19,
    JointMap,
    JointMapError,
    JointSet,
    Pose,
    detect_joint_map,
    extract_pose,
    pose_to_motion,
    pose_vectors,
    skeleton_for_jointset,
)
from wiimocapd.skeleton.kinematics import (
    Motion,
    Skeleton,
    clip_to_motion,
    drop_tpose_frame,
    forward_kinematics,
    is_tpose_first_frame,
    load_motion,
    motion_to_clip,
    resample,
    skeleton_from_clip,
)

__all__ = [
    "quat",
    "BVHClip",
    "BVHJoint",
    "format_bvh",
    "parse_bvh",
    "read_bvh",
    "write_bvh",
    "BANDAI_MAP",
    "CMU_DAZ_MAP",
    "CMU_MOTIONBUILDER_MAP",
    "JOINTS_18",
    "JOINTS_19",
    "JointMap",
    "JointMapError",
    "JointSet",
    "Pose",
    "detect_joint_map",
    "extract_pose",
    "pose_to_motion",
    "pose_vectors",
    "skeleton_for_jointset",
    "Motion",
    "Skeleton",
    "clip_to_motion",
    "drop_tpose_frame",
    "forward_kinematics",
    "is_tpose_first_frame",
    "load_motion",
    "motion_to_clip",
    "resample",
    "skeleton_from_clip",
]
