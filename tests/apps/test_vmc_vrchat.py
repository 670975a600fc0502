"""VMC and VRChat OSC packets, decoded by python-osc (an independent parser)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
from pythonosc.osc_bundle import OscBundle
from scipy.spatial.transform import Rotation

from wiimocapd.client import StreamSkeleton
from wiimocapd.errors import ConfigError
from wiimocapd.outputs._udp import parse_target
from wiimocapd.outputs.vmc import VmcEncoder, unity_position, unity_rotation
from wiimocapd.outputs.vrchat import TRACKERS, VrchatEncoder, unity_euler_deg
from wiimocapd.skeleton import quat


def _decode(packets: list[bytes]) -> list[Any]:
    return [m for p in packets for m in OscBundle(p)]


def _unity_rotate(xyzw: tuple[float, ...], v: tuple[float, float, float]) -> np.ndarray:
    return Rotation.from_quat(xyzw).apply(v)


def test_a_vmc_frame_is_ok_time_root_then_every_humanoid_bone(
        model_skeleton: StreamSkeleton) -> None:
    enc = VmcEncoder(model_skeleton)
    packets = enc.packets(model_skeleton.rest_rotations, 12.5)
    assert all(len(p) <= 1400 for p in packets)
    msgs = _decode(packets)
    assert [m.address for m in msgs[:3]] == ["/VMC/Ext/OK", "/VMC/Ext/T", "/VMC/Ext/Root/Pos"]
    assert msgs[0].params == [1, 3, 0, 1]
    assert msgs[1].params == [12.5]
    assert msgs[2].params == ["root", 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]
    bones = {m.params[0]: m.params[1:] for m in msgs[3:]}
    assert all(m.address == "/VMC/Ext/Bone/Pos" for m in msgs[3:])
    assert set(bones) == {h for h in model_skeleton.humanoid if h}
    assert len(bones) >= 15
    for name, args in bones.items():
        assert len(args) == 7 and all(isinstance(a, float) for a in args)
        # the T-pose is identity for every bone, as VRM's normalised bones are
        assert abs(args[6]) == pytest.approx(1.0, abs=1e-6), name
    # Unity: left-handed, the avatar facing +Z, its left arm along -X, legs below the hips
    assert bones["LeftLowerArm"][0] < -0.2 and bones["RightLowerArm"][0] > 0.2
    assert bones["LeftUpperLeg"][0] < 0 < bones["RightUpperLeg"][0]
    assert bones["LeftLowerLeg"][1] < -0.3
    assert 0.8 < bones["Hips"][1] < 1.2  # hip height of 1.70 m standing


def test_tracking_flag_drops_to_zero_while_sensors_are_missing(
        model_skeleton: StreamSkeleton) -> None:
    msgs = _decode(VmcEncoder(model_skeleton).packets(model_skeleton.rest_rotations, 0.0, False))
    assert msgs[0].params == [1, 3, 0, 0]


def test_unity_mirror_keeps_what_a_rotation_does_to_the_body() -> None:
    """Raising the left arm forward in our space is raising the left arm forward in Unity."""
    for seed in range(10):
        q = Rotation.random(random_state=seed)
        v = np.random.default_rng(seed).normal(size=3)
        ours = q.apply(v)
        wxyz = q.as_quat()[[3, 0, 1, 2]]
        theirs = _unity_rotate(unity_rotation(wxyz), unity_position(v))
        np.testing.assert_allclose(theirs, unity_position(ours), atol=1e-12)


def test_a_left_arm_lowered_from_the_tpose_points_down_in_unity(
        model_skeleton: StreamSkeleton) -> None:
    sk = model_skeleton
    i = sk.joints.index("UpperArm_L")
    # in T-pose space: the left arm chain turned -80 deg about +Z (forward): +X swings to -Y
    down = quat.from_axis_angle([0.0, 0.0, 1.0], -math.radians(80))
    chain = {i}
    for j, p in enumerate(sk.parents):
        if p in chain:
            chain.add(j)
    world = [quat.multiply(down, sk.rest_world[j]) if j in chain else np.asarray(sk.rest_world[j])
             for j in range(len(sk.joints))]
    pose = [world[j] if p < 0 else quat.multiply(quat.conjugate(world[p]), world[j])
            for j, p in enumerate(sk.parents)]
    msgs = _decode(VmcEncoder(sk).packets([list(q) for q in pose], 0.0))
    bones = {m.params[0]: m.params[1:] for m in msgs[3:]}
    xyzw = tuple(bones["LeftUpperArm"][3:])
    arm = _unity_rotate(xyzw, (-1.0, 0.0, 0.0))  # the Unity T-pose left arm points along -X
    assert arm[1] < -0.95
    assert abs(bones["LeftLowerArm"][6]) == pytest.approx(1.0, abs=1e-6)  # elbow unbent


def test_unity_euler_angles_are_transform_euler_angles() -> None:
    """Unity applies Z, then X, then Y about the world axes: R = Ry Rx Rz."""
    for seed in range(20):
        r = Rotation.random(random_state=seed)
        x, y, z = unity_euler_deg(tuple(r.as_quat()))
        back = Rotation.from_euler("YXZ", [y, x, z], degrees=True)
        np.testing.assert_allclose(back.as_matrix(), r.as_matrix(), atol=1e-9)
        assert -90 <= x <= 90 and -180 <= y <= 180 and -180 <= z <= 180


def test_vrchat_trackers_stand_on_the_floor_scaled_to_the_height(
        model_skeleton: StreamSkeleton) -> None:
    sk = model_skeleton
    tall = VrchatEncoder(sk, height_m=1.70).positions(sk.rest_rotations)
    short = VrchatEncoder(sk, height_m=1.50).positions(sk.rest_rotations)
    assert set(tall) == {n for n, _ in TRACKERS}
    assert 0.8 <= tall[1][1] <= 1.1  # the hip of a 1.70 m person standing
    assert tall[3][1] >= 0 and tall[4][1] >= 0 and min(tall[3][1], tall[4][1]) < 0.15
    assert tall[7][0] < 0 < tall[8][0]  # elbows: left on Unity's -X
    assert short[1][1] == pytest.approx(tall[1][1] * 1.5 / 1.7)
    msgs = _decode(VrchatEncoder(sk).packets(sk.rest_rotations))
    addresses = [m.address for m in msgs]
    assert addresses == [f"/tracking/trackers/{n}/{k}" for n, _ in TRACKERS
                         for k in ("position", "rotation")]
    assert all(len(m.params) == 3 and all(isinstance(a, float) for a in m.params) for m in msgs)
    rotations = [m.params for m in msgs if m.address.endswith("rotation")]
    assert max(abs(a) for r in rotations for a in r) < 1e-4  # T-pose: no rotation


@pytest.mark.parametrize("text", ["nohost", "host:0", "host:99999", ":9000", "host:abc"])
def test_a_bad_target_names_the_output(text: str) -> None:
    with pytest.raises(ConfigError, match="vmc target"):
        parse_target(text, "vmc target")


def test_ipv6_targets_parse() -> None:
    assert parse_target("[::1]:39539", "vmc") == ("::1", 39539)
