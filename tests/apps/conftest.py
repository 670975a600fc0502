"""Skeletons shared by the app-output tests: the bundled model's, and a canonical T-pose one."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from wiimocapd.client import StreamSkeleton
from wiimocapd.skeleton import JOINTS_18

#: A T-pose body on the pose set's joints: Y up, facing +Z, left along +X (metres).
CANON_OFFSETS = {
    "Hips": (0.0, 0.95, 0.0), "Spine": (0.0, 0.12, 0.0), "Chest": (0.0, 0.15, 0.0),
    "Neck": (0.0, 0.2, 0.0), "Shoulder_L": (0.04, 0.17, 0.0), "UpperArm_L": (0.12, 0.0, 0.0),
    "LowerArm_L": (0.28, 0.0, 0.0), "Hand_L": (0.25, 0.0, 0.0), "Shoulder_R": (-0.04, 0.17, 0.0),
    "UpperArm_R": (-0.12, 0.0, 0.0), "LowerArm_R": (-0.28, 0.0, 0.0), "Hand_R": (-0.25, 0.0, 0.0),
    "UpperLeg_L": (0.09, -0.05, 0.0), "LowerLeg_L": (0.0, -0.42, 0.0), "Foot_L": (0.0, -0.42, 0.0),
    "UpperLeg_R": (-0.09, -0.05, 0.0), "LowerLeg_R": (0.0, -0.42, 0.0),
    "Foot_R": (0.0, -0.42, 0.0),
}
CANON_ENDS = {"Neck": (0.0, 0.07, 0.0), "Foot_L": (0.0, -0.06, 0.14), "Foot_R": (0.0, -0.06, 0.14)}


def canon_skeleton() -> tuple[tuple[str, ...], tuple[int, ...], np.ndarray, list[Any]]:
    joints, parents = JOINTS_18.joints, JOINTS_18.parents
    offsets = np.array([CANON_OFFSETS[j] for j in joints])
    ends = [None if j not in CANON_ENDS else np.array(CANON_ENDS[j]) for j in joints]
    return joints, parents, offsets, ends


@pytest.fixture(scope="session")
def bundled_model() -> Any:
    from wiimocapd.bundled import bundled_model_path
    from wiimocapd.model.runtime import load_pose_model

    path = bundled_model_path()
    assert path is not None
    return load_pose_model(path)


@pytest.fixture(scope="session")
def model_skeleton_msg(bundled_model: Any) -> dict[str, Any]:
    from wiimocapd.publish import wire

    return wire.skeleton_message_of(bundled_model.skeleton)


@pytest.fixture(scope="session")
def model_skeleton(model_skeleton_msg: dict[str, Any]) -> StreamSkeleton:
    return StreamSkeleton.from_message(model_skeleton_msg)
