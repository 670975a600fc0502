"""The 18-joint pose set: maps from the Bandai and CMU skeletons keep global rotations/positions."""

from __future__ import annotations

import numpy as np
import pytest

from skeleton_bvh_samples import (
    MOCAP_DIR,
    build_bvh,
    cmu_daz_joints,
    cmu_motionbuilder_joints,
    random_motion,
)
from wiimocapd.layout import DEFAULT_LAYOUT
from wiimocapd.skeleton import quat
from wiimocapd.skeleton.bvh import format_bvh, parse_bvh, read_bvh
from wiimocapd.skeleton.jointset import (
    BANDAI_MAP,
    JOINTS_18,
    JOINTS_19,
    JointMapError,
    Pose,
    detect_joint_map,
    extract_pose,
    make_joint_map,
    pose_to_motion,
    pose_vectors,
    skeleton_for_jointset,
)
from wiimocapd.skeleton.kinematics import Skeleton, clip_to_motion, motion_to_clip


def mocap_motion(name: str = "dataset-1_walk_normal_001.bvh"):
    return clip_to_motion(read_bvh(MOCAP_DIR / name))


def sign_aligned_close(a: np.ndarray, b: np.ndarray, atol: float) -> None:
    np.testing.assert_allclose(quat.align_hemisphere(a, b), b, atol=atol)


def test_joints_18_layout() -> None:
    assert JOINTS_18.n_joints == 18 and 4 * JOINTS_18.n_joints == 72
    assert JOINTS_18.joints[0] == "Hips" and JOINTS_18.parents[0] == -1
    assert {s.joint for s in DEFAULT_LAYOUT.sensors} <= set(JOINTS_18.joints)
    assert "Head" not in JOINTS_18.joints and "Head" in JOINTS_19.joints
    assert JOINTS_18.joints[JOINTS_18.parents[JOINTS_18.index("LowerArm_L")]] == "UpperArm_L"
    assert JOINTS_18.joints[JOINTS_18.parents[JOINTS_18.index("UpperLeg_R")]] == "Hips"
    assert JOINTS_18.indices(["Hips", "Foot_R"]) == [0, 17]
    with pytest.raises(KeyError):
        JOINTS_18.index("Toes_L")


@pytest.mark.parametrize("jointset", [JOINTS_18, JOINTS_19])
def test_bandai_pose_reproduces_source_fk(jointset) -> None:
    m = mocap_motion()
    jm = detect_joint_map(m.skeleton, jointset)
    assert jm.name == "bandai"
    pose = extract_pose(m, jm)
    assert pose.local_rotations.shape == (m.n_frames, jointset.n_joints, 4)
    src = [m.skeleton.index(s) for s in jm.sources]
    p_src, r_src = m.global_pose()
    # the Bandai files' non-root position channels equal the OFFSETs only to ~1e-5 cm: take the
    # clip's own (constant) translations for an exact comparison, the OFFSETs for a 1 µm one
    exact_sk = skeleton_for_jointset(
        m.skeleton, jm, source_offsets=m.local_translations.mean(axis=0)
    )
    p, r = pose_to_motion(pose, exact_sk).global_pose()
    np.testing.assert_allclose(p, p_src[:, src], atol=1e-6)
    sign_aligned_close(r, r_src[:, src], atol=1e-9)
    p_off, _ = pose_to_motion(pose, skeleton_for_jointset(m.skeleton, jm)).global_pose()
    np.testing.assert_allclose(p_off, p_src[:, src], atol=1e-4)
    np.testing.assert_allclose(pose.root_position, p_src[:, m.skeleton.index("Hips")], atol=1e-9)


def test_neck_end_site_carries_the_head_position() -> None:
    m = mocap_motion()
    sk18 = skeleton_for_jointset(m.skeleton, BANDAI_MAP, m.local_translations.mean(axis=0))
    pose = extract_pose(m, BANDAI_MAP)
    p, r = pose_to_motion(pose, sk18).global_pose()
    neck = JOINTS_18.index("Neck")
    head = p[:, neck] + quat.rotate(r[:, neck], sk18.end_sites[neck])
    p_src, _ = m.global_pose()
    np.testing.assert_allclose(head, p_src[:, m.skeleton.index("Head")], atol=1e-6)


def _cmu_motion(joints_fn, still=(), n=20, seed=1):
    joints = joints_fn()
    text = build_bvh(joints, random_motion(joints, n, seed=seed, tpose_first=False, still=still))
    return clip_to_motion(parse_bvh(text, "cmu.bvh"))


@pytest.mark.parametrize(
    ("joints_fn", "name", "skipped"),
    [
        (cmu_motionbuilder_joints, "cmu-motionbuilder", ("LHipJoint", "RHipJoint", "LowerBack")),
        (cmu_daz_joints, "cmu-daz", ("lButtock", "rButtock")),
    ],
)
def test_cmu_conventions_detected_and_composed(joints_fn, name, skipped) -> None:
    # skipped intermediate joints at rest: mapped joints keep global rotations and positions
    m = _cmu_motion(joints_fn, still=skipped)
    jm = detect_joint_map(m.skeleton)
    assert jm.name == name
    pose = extract_pose(m, jm)
    sk = skeleton_for_jointset(m.skeleton, jm)
    p, r = pose_to_motion(pose, sk).global_pose()
    src = [m.skeleton.index(s) for s in jm.sources]
    p_src, r_src = m.global_pose()
    np.testing.assert_allclose(p, p_src[:, src], atol=1e-9)
    sign_aligned_close(r, r_src[:, src], atol=1e-12)
    # rotating skipped joints: rotations are still exact (composition), positions only approximately
    moving = _cmu_motion(joints_fn)
    pose2 = extract_pose(moving, jm)
    _, r2 = pose_to_motion(pose2, sk).global_pose()
    sign_aligned_close(r2, moving.global_pose()[1][:, src], atol=1e-12)


def test_cmu_chains_compose_skipped_joints() -> None:
    m = _cmu_motion(cmu_motionbuilder_joints)
    jm = detect_joint_map(m.skeleton)
    chains = {
        JOINTS_18.joints[i]: [m.skeleton.names[c] for c in ch]
        for i, ch in enumerate(jm.chains(m.skeleton))
    }
    assert chains["Hips"] == ["Hips"]
    assert chains["Spine"] == ["LowerBack", "Spine"]
    assert chains["UpperLeg_L"] == ["LHipJoint", "LeftUpLeg"]
    assert chains["Chest"] == ["Spine1"]
    bandai = mocap_motion()
    root_chain = [bandai.skeleton.names[c] for c in BANDAI_MAP.chains(bandai.skeleton)[0]]
    assert root_chain == ["joint_Root", "Hips"]


def test_detection_failure_lists_missing_joints() -> None:
    sk = Skeleton(("Hips", "Spine", "LeftUpLeg"), (-1, 0, 0), np.zeros((3, 3)))
    with pytest.raises(JointMapError) as info:
        detect_joint_map(sk)
    msg = str(info.value)
    assert "3 joints: Hips, Spine, LeftUpLeg" in msg
    assert "cmu-motionbuilder misses Spine1, Neck, LeftShoulder" in msg
    assert "bandai misses Chest" in msg and "cmu-daz misses hip" in msg


def test_wrong_ancestry_is_an_error() -> None:
    names = {n: n for n in JOINTS_19.joints}
    names["LowerArm_L"] = "LowerArm_R"
    jm = make_joint_map("swapped", names)
    m = mocap_motion("dataset-1_dash_normal_001.bvh")
    with pytest.raises(JointMapError, match="not an ancestor"):
        extract_pose(m, jm)


def test_pose_exports_to_bvh_and_back() -> None:
    m = mocap_motion("dataset-1_dash_normal_001.bvh")
    pose = extract_pose(m, BANDAI_MAP)
    sk = skeleton_for_jointset(m.skeleton, BANDAI_MAP)
    motion = pose_to_motion(pose, sk)
    clip = motion_to_clip(motion, "ZXY", with_positions="root")
    text = format_bvh(clip, precision=10)
    back = clip_to_motion(parse_bvh(text))
    assert back.skeleton.names == JOINTS_18.joints
    p0, r0 = motion.global_pose()
    p1, r1 = back.global_pose()
    np.testing.assert_allclose(p1, p0, atol=1e-6)
    assert np.max(quat.geodesic_angle(r0, r1)) < 1e-8
    with pytest.raises(ValueError):
        pose_to_motion(pose, m.skeleton)


def test_pose_vectors_are_hemisphere_consistent() -> None:
    m = mocap_motion()
    pose = extract_pose(m, BANDAI_MAP)
    flipped = (
        pose.local_rotations
        * np.where(np.random.default_rng(0).random(pose.local_rotations.shape[:2]) < 0.5, -1, 1)[
            ..., None
        ]
    )
    ref = quat.mean_quaternion(flipped)
    v = pose_vectors(flipped, ref)
    assert v.shape == (m.n_frames, 72)
    q = v.reshape(m.n_frames, 18, 4)
    assert np.all(np.sum(q * ref, axis=-1) >= 0)
    assert np.max(np.linalg.norm(np.diff(q, axis=0), axis=-1)) < 0.5  # no ±q jumps frame to frame
    with pytest.raises(ValueError):
        Pose(JOINTS_18, np.zeros((3, 17, 4)), np.zeros((3, 3)), 0.1)
