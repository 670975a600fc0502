"""``eval --plot`` draws angle curves without the ±180° wrap jumps."""

from __future__ import annotations

import numpy as np

from wiimocapd.commands.evaluate import angle_curves
from wiimocapd.skeleton import detect_joint_map, extract_pose, load_motion, quat

from .test_humanoid import FIXTURES


def test_the_demo_walks_right_thigh_is_one_continuous_curve() -> None:
    motion = load_motion(FIXTURES / "demo.gt.bvh")
    pose = extract_pose(motion, detect_joint_map(motion.skeleton))
    ji = [pose.jointset.joints.index(j) for j in ("UpperLeg_R", "UpperLeg_L", "LowerArm_L")]
    raw = quat.to_euler(pose.local_rotations[:, ji], "ZXY", degrees=True)
    assert np.abs(np.diff(raw, axis=0)).max() > 300  # the wrap the plot used to show
    gt, est = angle_curves(pose.local_rotations, pose.local_rotations, ji)
    assert np.abs(np.diff(gt, axis=0)).max() < 30
    np.testing.assert_allclose(est, gt)


def test_an_estimate_on_the_other_side_of_the_wrap_is_drawn_beside_the_truth() -> None:
    z = np.radians(np.linspace(170.0, 190.0, 50))
    gt = quat.from_axis_angle([0.0, 0.0, 1.0], z)[:, None]
    est = quat.from_axis_angle([0.0, 0.0, 1.0], z + np.radians(2.0))[:, None]
    g, e = angle_curves(est, gt, [0])
    assert np.abs(np.diff(g[:, 0, 0])).max() < 1.0
    np.testing.assert_allclose(e[:, 0, 0] - g[:, 0, 0], 2.0, atol=1e-6)
