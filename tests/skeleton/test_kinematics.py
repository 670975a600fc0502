"""Forward kinematics by hand, BVH channel semantics, Motion ↔ BVH, resampling, T-pose frames."""

from __future__ import annotations

import numpy as np
import pytest

from skeleton_bvh_samples import MOCAP_DIR, build_bvh, cmu_motionbuilder_joints, random_motion
from wiimocapd.skeleton import quat
from wiimocapd.skeleton.bvh import format_bvh, parse_bvh, read_bvh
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
)


def mocap_clip(name: str = "dataset-1_walk_normal_001.bvh"):
    return read_bvh(MOCAP_DIR / name)


def chain_bvh(root_channels: str, root_values: str, b_channels: str, b_values: str) -> str:
    return f"""HIERARCHY
ROOT A
{{
\tOFFSET 0 0 0
\tCHANNELS 6 Xposition Yposition Zposition {root_channels}
\tJOINT B
\t{{
\t\tOFFSET 0 2 0
\t\tCHANNELS 3 {b_channels}
\t\tJOINT C
\t\t{{
\t\t\tOFFSET 0 0 3
\t\t\tCHANNELS 3 Zrotation Xrotation Yrotation
\t\t\tEnd Site
\t\t\t{{
\t\t\t\tOFFSET 1 0 0
\t\t\t}}
\t\t}}
\t}}
}}
MOTION
Frames: 1
Frame Time: 0.0333333
10 0 0 {root_values} {b_values} 0 0 0
"""


def test_fk_three_joint_chain_by_hand() -> None:
    """A rotated 90° about Z, B rotated 90° about X (worked out on paper).

    p_A = (10, 0, 0); p_B = p_A + Rz90·(0, 2, 0) = (8, 0, 0);
    p_C = p_B + Rz90·Rx90·(0, 0, 3) = (8, 0, 0) + Rz90·(0, -3, 0) = (11, 0, 0).
    """
    sk = Skeleton(("A", "B", "C"), (-1, 0, 1), np.array([[0, 0, 0], [0, 2, 0], [0, 0, 3.0]]))
    rz = quat.from_axis_angle([0, 0, 1], np.pi / 2)
    rx = quat.from_axis_angle([1, 0, 0], np.pi / 2)
    local = np.stack([rz, rx, quat.identity()])[None]
    pos, rot = forward_kinematics(sk, [[10.0, 0, 0]], local)
    np.testing.assert_allclose(pos[0], [[10, 0, 0], [8, 0, 0], [11, 0, 0]], atol=1e-12)
    np.testing.assert_allclose(
        quat.to_matrix(rot[0, 2]), [[0, 0, 1], [1, 0, 0], [0, 1, 0]], atol=1e-12
    )
    # the same pose from BVH text
    m = clip_to_motion(
        parse_bvh(
            chain_bvh(
                "Zrotation Xrotation Yrotation", "90 0 0", "Zrotation Xrotation Yrotation", "0 90 0"
            )
        )
    )
    p2, r2 = m.global_pose()
    np.testing.assert_allclose(p2[0], pos[0], atol=1e-12)
    np.testing.assert_allclose(r2, rot, atol=1e-12)


def test_euler_order_follows_channel_list() -> None:
    """Same numbers z=90, x=90 on A: ZXY gives Rz·Rx, XYZ gives Rx·Rz, so B lands elsewhere.

    ZXY: Rz90·Rx90·(0, 2, 0) = Rz90·(0, 0, 2) = (0, 0, 2)   → p_B = (10, 0, 2)
    XYZ: Rx90·Rz90·(0, 2, 0) = Rx90·(-2, 0, 0) = (-2, 0, 0) → p_B = (8, 0, 0)
    """
    zxy = clip_to_motion(
        parse_bvh(
            chain_bvh(
                "Zrotation Xrotation Yrotation", "90 90 0", "Zrotation Xrotation Yrotation", "0 0 0"
            )
        )
    )
    xyz = clip_to_motion(
        parse_bvh(
            chain_bvh(
                "Xrotation Yrotation Zrotation", "90 0 90", "Zrotation Xrotation Yrotation", "0 0 0"
            )
        )
    )
    np.testing.assert_allclose(zxy.global_pose()[0][0, 1], [10, 0, 2], atol=1e-12)
    np.testing.assert_allclose(xyz.global_pose()[0][0, 1], [8, 0, 0], atol=1e-12)
    # p_C: ZXY: + Rz·Rx·(0,0,3) = Rz·(0,-3,0) = (3,0,0);
    #      XYZ: + Rx·Rz·(0,0,3) = Rx·(0,0,3) = (0,-3,0)
    np.testing.assert_allclose(zxy.global_pose()[0][0, 2], [13, 0, 2], atol=1e-12)
    np.testing.assert_allclose(xyz.global_pose()[0][0, 2], [8, -3, 0], atol=1e-12)


def test_partial_and_repeated_rotation_channels() -> None:
    text = chain_bvh(
        "Zrotation Xrotation Yrotation", "0 0 0", "Zrotation Xrotation Zrotation", "30 90 -30"
    )
    m = clip_to_motion(parse_bvh(text))
    expect = quat.multiply(
        quat.multiply(
            quat.from_axis_angle([0, 0, 1], np.pi / 6), quat.from_axis_angle([1, 0, 0], np.pi / 2)
        ),
        quat.from_axis_angle([0, 0, 1], -np.pi / 6),
    )
    np.testing.assert_allclose(m.local_rotations[0, 1], expect, atol=1e-12)
    one = text.replace("CHANNELS 3 Zrotation Xrotation Zrotation", "CHANNELS 1 Xrotation").replace(
        "30 90 -30", "90"
    )
    m1 = clip_to_motion(parse_bvh(one))
    np.testing.assert_allclose(
        m1.local_rotations[0, 1], quat.from_axis_angle([1, 0, 0], np.pi / 2), atol=1e-12
    )


def test_position_channels_override_offsets_per_axis() -> None:
    text = chain_bvh(
        "Zrotation Xrotation Yrotation", "0 0 0", "Zrotation Xrotation Yrotation", "0 0 0"
    )
    text = text.replace("\t\tCHANNELS 3 Zrotation Xrotation Yrotation\n\t\tJOINT C",
                        "\t\tCHANNELS 4 Yposition Zrotation Xrotation Yrotation\n\t\tJOINT C")
    text = text.replace("10 0 0 0 0 0 0 0 0", "10 0 0 0 0 0 5 0 0 0")
    m = clip_to_motion(parse_bvh(text))
    assert m.local_translations is not None
    np.testing.assert_allclose(m.local_translations[0, 1], [0, 5, 0])
    np.testing.assert_allclose(m.global_pose()[0][0, 1], [10, 5, 0])
    root_only = clip_to_motion(
        parse_bvh(
            chain_bvh(
                "Zrotation Xrotation Yrotation", "0 0 0", "Zrotation Xrotation Yrotation", "0 0 0"
            )
        )
    )
    assert root_only.local_translations is None
    np.testing.assert_allclose(root_only.root_position, [[10, 0, 0]])


def test_real_clip_is_plausible_human() -> None:
    m = clip_to_motion(mocap_clip())
    pos, _ = m.global_pose()
    n = m.skeleton.names
    assert m.local_rotations.shape == (m.n_frames, 22, 4)
    assert 80 < np.median(pos[:, n.index("Hips"), 1]) < 100  # cm, Y up
    assert 125 < np.median(pos[:, n.index("Head"), 1]) < 145
    assert np.min(pos[:, n.index("Toes_L"), 1]) < 8
    speed = np.linalg.norm(pos[-1, 1, [0, 2]] - pos[0, 1, [0, 2]]) / (m.n_frames * m.frame_time_s)
    assert 80 < speed < 180  # cm/s walking


@pytest.mark.parametrize("order", ["ZXY", "XYZ", "ZYX", "YXZ"])
def test_motion_to_clip_round_trip_preserves_fk(order: str) -> None:
    clip = mocap_clip("dataset-1_dash_normal_001.bvh")
    m = clip_to_motion(clip)
    with pytest.raises(ValueError, match="Hips"):
        motion_to_clip(m, order, with_positions="root")
    out = motion_to_clip(m, order, with_positions="auto")
    assert out.joints[1].channels[:3] == ["Xposition", "Yposition", "Zposition"]
    assert out.joints[2].channels == [f"{a}rotation" for a in order]
    back = clip_to_motion(parse_bvh(format_bvh(out, precision=10)))
    p0, r0 = m.global_pose()
    p1, r1 = back.global_pose()
    # "auto" drops the non-root position channels that only differ from OFFSET by ~1e-5 cm
    np.testing.assert_allclose(p1, p0, atol=1e-4)
    assert np.max(quat.geodesic_angle(r0, r1)) < 1e-8
    every = motion_to_clip(m, order, with_positions="all")
    assert all(j.channels[0] == "Xposition" for j in every.joints)
    p2, r2 = clip_to_motion(parse_bvh(format_bvh(every, precision=12))).global_pose()
    np.testing.assert_allclose(p2, p0, atol=1e-8)
    assert np.max(quat.geodesic_angle(r0, r2)) < 1e-9


def test_resample_30_to_60_keeps_source_frames_and_is_smooth() -> None:
    m = clip_to_motion(mocap_clip())
    r = resample(m, 60.0)
    assert r.n_frames == 2 * m.n_frames - 1
    assert r.frame_time_s == pytest.approx(1 / 60)
    even = r.local_rotations[::2]
    assert np.max(np.abs(even - m.local_rotations)) < 1e-9
    np.testing.assert_array_equal(r.root_position[::2], m.root_position)
    np.testing.assert_array_equal(r.local_translations[::2], m.local_translations)
    # odd frames: rotations halfway (slerp), positions on a smooth curve between neighbours
    odd = r.local_rotations[1::2]
    d0 = quat.geodesic_angle(odd, m.local_rotations[:-1])
    d1 = quat.geodesic_angle(odd, m.local_rotations[1:])
    np.testing.assert_allclose(d0, d1, atol=1e-9)
    hips = r.local_translations[:, 1]
    jerk = np.diff(hips, 3, axis=0)
    assert np.max(np.abs(jerk)) < 0.1 * np.max(np.abs(np.diff(hips, axis=0)))


def test_resample_cubic_beats_linear_on_a_smooth_path() -> None:
    sk = Skeleton(("A",), (-1,), np.zeros((1, 3)))
    t = np.arange(31) / 30.0
    path = np.stack([np.sin(2 * np.pi * t), np.cos(2 * np.pi * t), t], axis=1)
    rot = quat.from_axis_angle([0, 1, 0], 3 * t)[:, None]
    m = Motion(sk, 0.0333333, path, rot)
    r = resample(m, 60.0)
    tt = np.arange(r.n_frames) / 60.0
    truth = np.stack([np.sin(2 * np.pi * tt), np.cos(2 * np.pi * tt), tt], axis=1)
    err_cubic = np.max(np.abs(r.root_position - truth))
    linear = (path[:-1] + path[1:]) / 2
    err_linear = np.max(np.abs(linear - truth[1::2]))
    assert err_cubic < err_linear / 20
    np.testing.assert_allclose(
        quat.geodesic_angle(r.local_rotations[:, 0], quat.from_axis_angle([0, 1, 0], 3 * tt)),
        0,
        atol=1e-9,
    )
    down = resample(m, 10.0)
    assert down.n_frames == 11
    np.testing.assert_array_equal(down.root_position, path[::3])


def test_tpose_first_frame_detection() -> None:
    joints = cmu_motionbuilder_joints()
    text = build_bvh(joints, random_motion(joints, 30, tpose_first=True))
    m = clip_to_motion(parse_bvh(text))
    assert is_tpose_first_frame(m)
    d = drop_tpose_frame(m)
    assert d.n_frames == 29
    np.testing.assert_array_equal(d.local_rotations, m.local_rotations[1:])
    assert not is_tpose_first_frame(d)
    natural = clip_to_motion(
        parse_bvh(build_bvh(joints, random_motion(joints, 30, tpose_first=False)))
    )
    assert not is_tpose_first_frame(natural)
    assert drop_tpose_frame(natural) is natural
    assert not is_tpose_first_frame(clip_to_motion(mocap_clip()))


def test_load_motion_skip_tpose(tmp_path) -> None:
    joints = cmu_motionbuilder_joints()
    p = tmp_path / "cmu.bvh"
    p.write_text(build_bvh(joints, random_motion(joints, 10)))
    assert load_motion(p).n_frames == 9
    assert load_motion(p, skip_tpose=False).n_frames == 10
    assert load_motion(p, skip_tpose=True).n_frames == 9
    with pytest.raises(ValueError):
        load_motion(p, skip_tpose="yes")


def test_skeleton_and_motion_validate_shapes() -> None:
    with pytest.raises(ValueError):
        Skeleton(("A", "B"), (-1, 1), np.zeros((2, 3)))
    with pytest.raises(ValueError):
        Skeleton(("A", "A"), (-1, 0), np.zeros((2, 3)))
    sk = Skeleton(("A", "B"), (-1, 0), np.zeros((2, 3)))
    with pytest.raises(ValueError):
        Motion(sk, 0.1, np.zeros((3, 3)), np.zeros((3, 3, 4)))
    with pytest.raises(ValueError):
        forward_kinematics(sk, np.zeros((2, 3)), np.zeros((3, 2, 4)))
    with pytest.raises(KeyError, match="Z"):
        sk.index("Z")
