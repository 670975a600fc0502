"""The skeleton message's T-pose keys and the client's T-pose-relative rotations."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from tests.apps.conftest import canon_skeleton
from wiimocapd.client import StreamSkeleton, qangle_deg
from wiimocapd.errors import WireError
from wiimocapd.publish import wire
from wiimocapd.publish.wire import HUMANOID_BONES
from wiimocapd.skeleton import JOINTS_18, quat

FIXTURES = Path(__file__).resolve().parents[2] / "fixtures"


def _random_pose(n: int, seed: int, scale: float = 0.6) -> list[list[float]]:
    rv = np.random.default_rng(seed).normal(scale=scale, size=(n, 3))
    xyzw = Rotation.from_rotvec(rv).as_quat()
    return xyzw[:, [3, 0, 1, 2]].tolist()


def test_every_pose_set_joint_has_a_unity_humanoid_name() -> None:
    assert all(j in HUMANOID_BONES for j in JOINTS_18.joints)
    assert HUMANOID_BONES["UpperLeg_L"] == "LeftUpperLeg"
    assert HUMANOID_BONES["Shoulder_R"] == "RightShoulder"
    assert len(set(HUMANOID_BONES.values())) == len(HUMANOID_BONES)


def test_the_streamed_skeleton_is_a_humanoid_tpose(model_skeleton: StreamSkeleton) -> None:
    sk = model_skeleton
    assert sk.rest == "tpose"
    assert [h for h in sk.humanoid] == [HUMANOID_BONES[j] for j in sk.joints]
    d = {j: np.asarray(o) / np.linalg.norm(o) for j, o in zip(sk.joints, sk.tpose_offsets)}
    for j, want in (("Spine", (0, 1, 0)), ("Neck", (0, 1, 0)), ("LowerArm_L", (1, 0, 0)),
                    ("Hand_L", (1, 0, 0)), ("LowerArm_R", (-1, 0, 0)), ("LowerLeg_L", (0, -1, 0)),
                    ("Foot_R", (0, -1, 0))):
        assert np.dot(d[j], want) > 0.99, (j, d[j])
    assert d["UpperLeg_L"][0] > 0.9 and d["UpperLeg_R"][0] < -0.9  # left hip on +X
    assert d["Shoulder_L"][0] > 0 > d["Shoulder_R"][0]
    for leaf in ("Neck", "Hand_L", "Hand_R", "Foot_L", "Foot_R"):  # something to draw there
        assert sk.tpose_end_sites[sk.joints.index(leaf)] is not None, leaf
    toe = np.asarray(sk.tpose_end_sites[sk.joints.index("Foot_L")])
    assert toe[2] > 0.05  # the toes point forward
    assert 1.4 < sk.stature < 2.0


def test_the_rest_pose_itself_is_identity_relative_to_the_tpose(
        model_skeleton: StreamSkeleton) -> None:
    local = model_skeleton.tpose_local(model_skeleton.rest_rotations)
    assert max(qangle_deg(q) for q in local) < 1e-6


def test_tpose_relative_rotations_on_the_tpose_bones_reproduce_every_position(
        model_skeleton: StreamSkeleton) -> None:
    """What an engine does with them (identity-rest bones = tpose_offsets) is this pose."""
    sk = model_skeleton
    for seed in range(5):
        q = _random_pose(len(sk.joints), seed)
        pos, _ = sk.world(q)
        local = sk.tpose_local(q)
        rot = quat.identity(len(sk.joints))
        out = np.zeros((len(sk.joints), 3))
        for i, p in enumerate(sk.parents):
            if p < 0:
                rot[i], out[i] = local[i], sk.tpose_offsets[i]
            else:
                rot[i] = quat.multiply(rot[p], local[i])
                out[i] = out[p] + quat.rotate(rot[p], sk.tpose_offsets[i])
        np.testing.assert_allclose(out, pos, atol=1e-9)


def test_a_skeleton_with_other_joint_frames_gives_the_same_tpose_rotations() -> None:
    """A client reading a skeleton whose rest is not the T-pose (``rest_rotations`` not
    identity: each joint frame turned as a bind pose with every bone along +X has it) gets the
    same T-pose-relative rotations as from the T-pose description of that body."""
    joints, parents, offsets, ends = canon_skeleton()
    n = len(joints)
    frames = Rotation.random(n, random_state=4).as_quat()[:, [3, 0, 1, 2]]  # B_i

    def to_other(q: np.ndarray) -> np.ndarray:
        out = np.empty_like(q)
        for i, p in enumerate(parents):
            left = quat.identity() if p < 0 else quat.conjugate(frames[p])
            out[i] = quat.multiply(quat.multiply(left, q[i]), frames[i])
        return out

    def message(offs: Any, sites: Any, rest: Any) -> dict[str, Any]:
        body = wire.skeleton_message(joints=list(joints), parents=list(parents), offsets=offs)
        body.update(rest="tpose", rest_rotations=np.asarray(rest).tolist(),
                    end_sites=[None if e is None else list(e) for e in sites],
                    humanoid=[HUMANOID_BONES[j] for j in joints])
        return body

    other_off = np.array([offsets[i] if p < 0 else
                          quat.rotate(quat.conjugate(frames[p]), offsets[i])
                          for i, p in enumerate(parents)])
    other_ends = [None if e is None else quat.rotate(quat.conjugate(frames[i]), e)
                  for i, e in enumerate(ends)]
    canon = StreamSkeleton.from_message(message(offsets, ends, quat.identity(n)))
    other = StreamSkeleton.from_message(
        message(other_off, other_ends, to_other(quat.identity(n))))
    np.testing.assert_allclose(other.tpose_offsets, canon.tpose_offsets, atol=1e-12)
    for seed in range(4):
        q = np.array(_random_pose(n, 100 + seed))
        for qa, qb in zip(canon.tpose_local(q.tolist()), other.tpose_local(to_other(q).tolist())):
            assert abs(abs(float(np.dot(qa, qb))) - 1.0) < 1e-9
        np.testing.assert_allclose(canon.tpose_local(q.tolist()), q, atol=1e-12)


def test_a_bind_rest_has_no_tpose_to_relate_to() -> None:
    msg = {"joints": ["a"], "parents": [-1], "offsets": [[0.0, 1.0, 0.0]], "joints_version": 1,
           "rest": "bind"}
    with pytest.raises(WireError, match="bind"):
        StreamSkeleton.from_message(msg).tpose_local([[1.0, 0.0, 0.0, 0.0]])


def test_on_real_walking_the_legs_stay_near_the_tpose_and_hanging_arms_are_far(
        model_skeleton: StreamSkeleton) -> None:
    """The demo's ground truth (a walk) read as the daemon's skeleton reads it."""
    from wiimocapd.synthesis.takes import load_take

    take = load_take(FIXTURES / "demo.gt.bvh")
    sk = model_skeleton
    assert take.pose.jointset.joints == sk.joints
    frames = take.pose.local_rotations[::6]
    angle = {j: np.mean([qangle_deg(sk.tpose_local(f.tolist())[i]) for f in frames])
             for i, j in enumerate(sk.joints)}
    assert angle["UpperLeg_L"] < 40 and angle["UpperLeg_R"] < 40
    assert angle["Spine"] < 20 and angle["Hips"] < 25
    assert 45 < angle["UpperArm_L"] < 100 and 45 < angle["UpperArm_R"] < 100


@pytest.mark.parametrize("key,value", [
    ("rest_rotations", [[1.0, 0.0, 0.0]]), ("humanoid", "Hips"), ("rest", "a-pose"),
    ("end_sites", [[0.0, "x", 0.0]]),
    ("joints", ["a"] * 300), ("parents", [0]), ("offsets", [[float("nan"), 0.0, 0.0]]),
])
def test_a_malformed_skeleton_message_names_the_key(key: str, value: Any) -> None:
    msg = {"joints": ["a"], "parents": [-1], "offsets": [[0.0, 1.0, 0.0]], "joints_version": 1,
           key: value}
    with pytest.raises(WireError, match=key):
        StreamSkeleton.from_message(msg)
