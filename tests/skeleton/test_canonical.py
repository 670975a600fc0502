"""The canonical T-pose space: rest offsets, exact conversion, retargeting, one Skeleton type."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from wiimocapd.synthesis.takes import load_take, take_from_motion
from wiimocapd.skeleton import quat
from wiimocapd.skeleton.canonical import (
    BONE_DIRECTIONS,
    CanonicalError,
    canonical_body,
    canonical_skeleton,
    ensure_rest_offsets,
    from_canonical,
    rest_offsets,
    to_canonical,
    with_rest_offsets,
)
from wiimocapd.skeleton.jointset import JOINTS_18, Pose
from wiimocapd.skeleton.retarget import canonical_pose_of, load_target, motion_on_target, target_of
from wiimocapd.skeleton.skeleton import Skeleton

ROOT = Path(__file__).resolve().parents[2]
MOCAP = ROOT / "fixtures" / "mocap"
SKELETONS = ROOT / "fixtures" / "skeletons"
WALK = MOCAP / "dataset-1_walk_normal_001.bvh"


@pytest.fixture(scope="module")
def walk():
    return load_take(WALK)


def _angles(a, b):
    return np.degrees(quat.geodesic_angle(a, b))


def test_conversion_round_trip_and_positions(walk):
    src = walk.source_skeleton
    own = from_canonical(walk.pose.local_rotations, src)
    np.testing.assert_allclose(to_canonical(own, src), walk.pose.local_rotations, atol=1e-12)
    # the same joint positions on the source skeleton and on its canonical re-expression
    from wiimocapd.skeleton.kinematics import forward_kinematics

    p_src = forward_kinematics(src, walk.pose.root_position, own)[0]
    p_can = forward_kinematics(walk.skeleton, walk.pose.root_position, walk.pose.local_rotations)[0]
    assert np.abs(p_src - p_can).max() < 1e-12


def test_canonical_rest_is_the_tpose(walk):
    cs = walk.skeleton
    assert cs.is_canonical and cs.name == "canonical"
    for j, n in enumerate(cs.names):
        kids = [k for k in cs.children(j) if cs.names[k] in ("Spine", "Neck")] or cs.children(j)
        if len(kids) >= 1 and n not in ("Hips", "Chest"):
            bone = cs.offsets[kids[0]]
            np.testing.assert_allclose(bone / np.linalg.norm(bone), BONE_DIRECTIONS[n], atol=1e-9)
    names = list(cs.names)
    spine = cs.offsets[names.index("Spine")]
    np.testing.assert_allclose(spine / np.linalg.norm(spine), [0, 1, 0], atol=1e-9)
    assert cs.offsets[names.index("Shoulder_L"), 0] > 0 > cs.offsets[names.index("Shoulder_R"), 0]


def test_bandai_bind_is_not_a_body_pose_and_its_stance_maps_the_hinges(walk):
    with pytest.raises(CanonicalError, match="not a body pose"):
        rest_offsets(walk.source_skeleton.__class__(walk.source_skeleton.names,
                                                    walk.source_skeleton.parents,
                                                    walk.source_skeleton.offsets))
    A = walk.source_skeleton.rest_offsets
    names = list(walk.source_skeleton.names)
    # the rig's elbow and knee hinges (local Y) become the canonical ones (Y and X)
    for j, want in (("LowerArm_L", 1), ("LowerArm_R", 1), ("LowerLeg_L", 0), ("LowerLeg_R", 0)):
        h = quat.rotate(quat.conjugate(A[names.index(j)]), [0.0, 1.0, 0.0])
        assert abs(abs(h[want]) - 1.0) < 1e-9, (j, h)
    # and the shipped layout's old bone-frame faces are exactly the canonical faces
    from wiimocapd.layout import DEFAULT_LAYOUT

    old = {"forearm_l": (0, 1, 0), "upperarm_l": (0, 1, 0), "forearm_r": (0, -1, 0),
           "upperarm_r": (0, -1, 0), "shin_l": (0, 0, 1), "thigh_l": (0, 0, 1),
           "shin_r": (0, 0, -1), "thigh_r": (0, 0, -1)}
    for s in DEFAULT_LAYOUT.sensors:
        face = quat.rotate(quat.conjugate(A[names.index(s.joint)]), old[s.name])
        bone = np.asarray(BONE_DIRECTIONS[s.joint])
        face -= face.dot(bone) * bone  # only the part across the bone counts
        np.testing.assert_allclose(face / np.linalg.norm(face), s.face, atol=1e-6)


def test_a_standing_frame_is_near_identity_below_the_shoulders():
    bow = load_take(MOCAP / "dataset-1_bow_normal_001.bvh")
    a = _angles(bow.pose.local_rotations[0], quat.identity(18))
    names = list(bow.skeleton.names)
    for j in ("Spine", "Chest", "Neck", "UpperLeg_L", "UpperLeg_R", "LowerLeg_L", "LowerLeg_R"):
        assert a[names.index(j)] < 20, (j, a[names.index(j)])
    # arms hang: about 70-80 degrees from the T-pose, about the forward axis
    for j in ("UpperArm_L", "UpperArm_R"):
        assert 60 < a[names.index(j)] < 90


@pytest.mark.parametrize("name", ["cmu-daz", "cmu-motionbuilder"])
def test_cmu_bind_tpose_needs_only_its_name_map(name):
    target = load_target(SKELETONS / f"{name}.bvh")
    assert target.joint_map.name == name
    # a T-pose bind: rest offsets are small swings (bones not exactly on the axes), no twist
    A = target.jointset_skeleton.rest_offsets
    assert _angles(A, quat.identity(18)).max() < 35
    cs = canonical_skeleton(target.jointset_skeleton)
    arm = cs.offsets[list(cs.names).index("LowerArm_L")]
    np.testing.assert_allclose(arm / np.linalg.norm(arm), [1, 0, 0], atol=1e-9)


@pytest.mark.parametrize("name", ["cmu-daz", "cmu-motionbuilder"])
def test_retarget_to_cmu_and_back_is_the_same_take(walk, name):
    target = load_target(SKELETONS / f"{name}.bvh")
    motion = motion_on_target(walk.pose, target)
    assert motion.skeleton.n_joints > 18  # the whole CMU hierarchy, extra joints at rest
    back = canonical_pose_of(motion, target)
    np.testing.assert_allclose(quat.align_hemisphere(back, walk.pose.local_rotations),
                               walk.pose.local_rotations, atol=1e-12)
    # through the loader (resampling at the same rate is the identity)
    take = take_from_motion(motion, "x", "<mem>", "0" * 64)
    d = _angles(take.pose.local_rotations, walk.pose.local_rotations)
    assert d.max() < 1e-6


def test_same_motion_on_two_skeletons_gives_the_same_sensors(walk):
    """The shipped rig and a T-pose rig of the same body (other joint frames, other rest)."""
    from wiimocapd.synthesis.profiles import get_profile
    from wiimocapd.synthesis.synth import synthesize_session

    tpose_rig = Skeleton(walk.skeleton.names, walk.skeleton.parents, walk.skeleton.offsets,
                         None, walk.skeleton.end_sites)
    target = target_of(tpose_rig)
    assert target.joint_map.name == "bandai"  # same names, but its bind is a body pose
    other = take_from_motion(motion_on_target(walk.pose, target), walk.name, "<tpose rig>",
                             walk.sha256)
    src_a = from_canonical(walk.pose.local_rotations, walk.source_skeleton)
    src_b = from_canonical(other.pose.local_rotations, other.source_skeleton)
    assert _angles(src_a, src_b).max() > 45  # really different own rotations
    short = [t.with_pose(Pose(t.pose.jointset, t.pose.local_rotations[:120],
                              t.pose.root_position[:120], t.pose.frame_time_s))
             for t in (walk, other)]
    a, b = (synthesize_session(t, profile=get_profile("clean"), seed=3).arrays()[1]
            for t in short)
    assert a.shape == b.shape and np.abs(a - b).max() < 1e-9


def test_skeleton_json_round_trip_and_old_headers(walk):
    sk = walk.source_skeleton
    back = Skeleton.from_json(json.loads(json.dumps(sk.to_json())))
    assert back.names == sk.names and back.name == "bandai"
    np.testing.assert_array_equal(back.rest_offsets, sk.rest_offsets)
    old = {k: v for k, v in sk.to_json().items() if k not in ("rest_offsets", "name")}
    again = ensure_rest_offsets(Skeleton.from_json(old))
    np.testing.assert_allclose(again.rest_offsets, sk.rest_offsets, atol=1e-12)
    with pytest.raises(ValueError):
        Skeleton.from_json({**sk.to_json(), "rest_offsets": [[1, 0, 0, 0]]})


def test_canonical_body_scaled_to_lengths(walk):
    body = canonical_body(JOINTS_18.joints, JOINTS_18.parents, walk.skeleton.bone_lengths())
    np.testing.assert_allclose(body.bone_lengths(), walk.skeleton.bone_lengths(), atol=1e-12)
    assert body.is_canonical
    with pytest.raises(CanonicalError):
        with_rest_offsets(Skeleton(("a", "b"), (-1, 0), np.ones((2, 3))))


def test_a_new_convention_needs_only_its_name_map(walk, tmp_path, monkeypatch):
    """A rig nobody told us about (Mixamo-style names, T-pose bind): one name table, no stance."""
    from wiimocapd.skeleton import jointset

    text = (SKELETONS / "cmu-daz.bvh").read_text()
    daz = dict(jointset.CONVENTIONS["cmu-daz"])
    renamed = {v: f"mixamorig:{k}" for k, v in daz.items()}
    for old in sorted(renamed, key=len, reverse=True):  # whole names only
        text = "\n".join(line.replace(f"JOINT {old}", f"JOINT {renamed[old]}")
                         .replace(f"ROOT {old}", f"ROOT {renamed[old]}")
                         if line.strip() in (f"JOINT {old}", f"ROOT {old}") else line
                         for line in text.splitlines()) + "\n"
    path = tmp_path / "mixamo.bvh"
    path.write_text(text)
    with pytest.raises(Exception, match="no known joint naming"):
        load_target(path)
    monkeypatch.setitem(jointset.CONVENTIONS, "mixamo-like",
                        {k: f"mixamorig:{k}" for k in daz})
    target = load_target(path)
    assert target.joint_map.name == "mixamo-like"
    motion = motion_on_target(walk.pose, target)
    np.testing.assert_allclose(
        quat.align_hemisphere(canonical_pose_of(motion, target), walk.pose.local_rotations),
        walk.pose.local_rotations, atol=1e-12)


def test_skeleton_json_fuzz_raises_only_value_key_type_errors(walk):
    rng = np.random.default_rng(5)
    base = walk.source_skeleton.to_json()
    junk = [None, "x", -1, 1e309, float("nan"), [], [[1, 2]], {"a": 1}, [None] * 3, 10**9]
    for _ in range(300):
        d = json.loads(json.dumps(base))
        for _ in range(rng.integers(1, 4)):
            key = list(d)[rng.integers(len(d))]
            if isinstance(d[key], list) and d[key] and rng.random() < 0.5:
                d[key][rng.integers(len(d[key]))] = junk[rng.integers(len(junk))]
            else:
                d[key] = junk[rng.integers(len(junk))]
        try:
            sk = Skeleton.from_json(d)
        except (ValueError, KeyError, TypeError):
            continue
        assert np.isfinite(sk.offsets).all()


def test_degenerate_skeletons_raise_canonical_error(walk):
    rng = np.random.default_rng(2)
    sk = walk.source_skeleton
    for _ in range(100):
        offs = sk.offsets.copy()
        offs[rng.integers(1, 18, size=rng.integers(1, 6))] = 0.0
        if rng.random() < 0.3:
            offs = rng.normal(size=offs.shape)
        bad = Skeleton(sk.names, sk.parents, offs, None, sk.end_sites)
        try:
            ro = with_rest_offsets(bad, "bandai" if rng.random() < 0.5 else "")
        except CanonicalError:
            continue
        assert np.isfinite(ro.rest_offsets).all()
