"""Quaternion identities and conventions ([w, x, y, z], Hamilton, active, BVH intrinsic Euler)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from wiimocapd.skeleton import quat

ORDERS = ["XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX"]


def random_quats(n: int, seed: int = 0) -> np.ndarray:
    q = np.random.default_rng(seed).normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def same_rotation(a: np.ndarray, b: np.ndarray, atol: float = 1e-12) -> bool:
    return bool(np.all(np.abs(np.abs(np.sum(a * b, axis=-1)) - 1.0) < atol))


def test_axis_conventions_active_right_handed() -> None:
    qz = quat.from_axis_angle([0, 0, 1], np.pi / 2)
    np.testing.assert_allclose(qz, [np.sqrt(0.5), 0, 0, np.sqrt(0.5)])
    np.testing.assert_allclose(quat.rotate(qz, [1, 0, 0]), [0, 1, 0], atol=1e-15)
    np.testing.assert_allclose(quat.to_matrix(qz) @ [1, 0, 0], [0, 1, 0], atol=1e-15)


def test_multiply_applies_right_operand_first() -> None:
    a, b = random_quats(2, 1)
    v = np.array([0.3, -1.2, 2.0])
    np.testing.assert_allclose(
        quat.rotate(quat.multiply(a, b), v), quat.rotate(a, quat.rotate(b, v))
    )
    np.testing.assert_allclose(
        quat.to_matrix(quat.multiply(a, b)), quat.to_matrix(a) @ quat.to_matrix(b)
    )


def test_q_times_conjugate_is_identity_and_vectorised() -> None:
    q = random_quats(60).reshape(3, 5, 4, 4)
    np.testing.assert_allclose(
        quat.multiply(q, quat.conjugate(q)), quat.identity((3, 5, 4)), atol=1e-15
    )
    np.testing.assert_allclose(
        quat.multiply(quat.inverse(2 * q), 2 * q), quat.identity((3, 5, 4)), atol=1e-15
    )
    np.testing.assert_allclose(np.linalg.norm(quat.normalize(3 * q), axis=-1), 1.0)
    with pytest.raises(ValueError):
        quat.normalize(np.zeros(4))


def test_matrix_round_trip_and_scipy_agreement() -> None:
    q = random_quats(200, 2)
    m = quat.to_matrix(q)
    np.testing.assert_allclose(m, Rotation.from_quat(q[:, [1, 2, 3, 0]]).as_matrix(), atol=1e-14)
    assert same_rotation(quat.from_matrix(m), q)
    assert quat.from_matrix(m.reshape(10, 20, 3, 3)).shape == (10, 20, 4)


@pytest.mark.parametrize("order", ORDERS)
def test_euler_matches_scipy_and_round_trips(order: str) -> None:
    rng = np.random.default_rng(3)
    ang = rng.uniform(-np.pi, np.pi, size=(100, 3))
    ang[:, 1] = rng.uniform(-1.5, 1.5, size=100)
    for intrinsic in (True, False):
        seq = order if intrinsic else order.lower()
        q = quat.from_euler(ang, order, intrinsic=intrinsic)
        ref = Rotation.from_euler(seq, ang).as_quat()[:, [3, 0, 1, 2]]
        assert same_rotation(q, ref)
        np.testing.assert_allclose(quat.to_euler(q, order, intrinsic=intrinsic), ang, atol=1e-10)
    np.testing.assert_allclose(
        quat.from_euler(np.rad2deg(ang), order, degrees=True),
        quat.from_euler(ang, order),
        atol=1e-15,
    )


def test_bvh_zxy_is_rz_rx_ry_on_column_vectors() -> None:
    z, x, y = 0.3, -0.7, 1.1
    rz = quat.to_matrix(quat.from_axis_angle([0, 0, 1], z))
    rx = quat.to_matrix(quat.from_axis_angle([1, 0, 0], x))
    ry = quat.to_matrix(quat.from_axis_angle([0, 1, 0], y))
    np.testing.assert_allclose(
        quat.to_matrix(quat.from_euler([z, x, y], "ZXY")), rz @ rx @ ry, atol=1e-15
    )
    np.testing.assert_allclose(
        quat.to_matrix(quat.from_euler([z, x, y], "ZXY", intrinsic=False)), ry @ rx @ rz, atol=1e-15
    )


def test_proper_euler_order_is_accepted() -> None:
    ang = np.array([0.4, 0.9, -0.2])
    q = quat.from_euler(ang, "ZXZ")
    assert same_rotation(q, Rotation.from_euler("ZXZ", ang).as_quat()[[3, 0, 1, 2]])
    with pytest.raises(ValueError):
        quat.from_euler(ang, "ZZX")


def test_slerp_endpoints_midpoint_and_shortest_path() -> None:
    q0, q1 = random_quats(2, 4)
    np.testing.assert_allclose(quat.slerp(q0, q1, 0.0), q0, atol=1e-15)
    assert same_rotation(quat.slerp(q0, q1, 1.0), q1)
    theta = quat.geodesic_angle(q0, q1)
    mid = quat.slerp(q0, q1, 0.5)
    np.testing.assert_allclose(quat.geodesic_angle(q0, mid), theta / 2, atol=1e-12)
    np.testing.assert_allclose(quat.geodesic_angle(mid, q1), theta / 2, atol=1e-12)
    # -q1 is the same rotation: slerp must take the same (short) arc
    np.testing.assert_allclose(quat.slerp(q0, -q1, 0.5), mid, atol=1e-12)
    t = np.linspace(0, 1, 11)
    path = quat.slerp(np.broadcast_to(q0, (11, 4)), np.broadcast_to(q1, (11, 4)), t)
    np.testing.assert_allclose(quat.geodesic_angle(q0, path), t * theta, atol=1e-12)
    near = quat.slerp(q0, quat.normalize(q0 + 1e-12), 0.5)
    assert same_rotation(near, q0)


def test_log_exp_inverse_and_small_angles() -> None:
    q = random_quats(100, 5)
    assert same_rotation(quat.exp(quat.log(q)), q)
    r = np.random.default_rng(6).normal(size=(100, 3))
    r *= (np.pi - 1e-6) / np.maximum(np.pi, np.linalg.norm(r, axis=-1, keepdims=True))
    np.testing.assert_allclose(quat.log(quat.exp(r)), r, atol=1e-10)
    tiny = np.array([1e-9, -2e-9, 3e-10])
    np.testing.assert_allclose(quat.log(quat.exp(tiny)), tiny, rtol=1e-9)
    np.testing.assert_allclose(
        np.linalg.norm(quat.log(q), axis=-1), quat.geodesic_angle(q, quat.identity())
    )
    np.testing.assert_allclose(
        quat.log(q), Rotation.from_quat(q[:, [1, 2, 3, 0]]).as_rotvec(), atol=1e-12
    )


def test_geodesic_symmetric_sign_blind_triangle() -> None:
    a, b, c = random_quats(300, 7).reshape(3, 100, 4)
    dab = quat.geodesic_angle(a, b)
    np.testing.assert_allclose(dab, quat.geodesic_angle(b, a))
    np.testing.assert_allclose(dab, quat.geodesic_angle(a, -b))
    assert np.all(dab <= np.pi + 1e-12) and np.all(dab >= 0)
    assert np.all(quat.geodesic_angle(a, c) <= dab + quat.geodesic_angle(b, c) + 1e-12)
    assert np.all(quat.geodesic_angle(a, a) < 1e-15)
    qz = quat.from_axis_angle([0, 0, 1], 0.5)
    np.testing.assert_allclose(quat.geodesic_angle(quat.identity(), qz), 0.5)
    # the acos formula from ANCHORS §4 (for unit inputs)
    np.testing.assert_allclose(
        dab, 2 * np.arccos(np.minimum(1, np.abs(np.sum(a * b, -1)))), atol=1e-7
    )


def test_align_hemisphere_to_per_joint_reference_not_w_positive() -> None:
    # a thigh near 180° wobbles across w = 0; a w >= 0 rule would flip it, a reference must not
    thigh = quat.from_axis_angle([1, 0, 0], np.pi + np.linspace(-0.2, 0.2, 9))
    ref = quat.from_axis_angle([1, 0, 0], np.pi)
    signs = np.where(np.arange(9) % 2 == 0, 1.0, -1.0)[:, None]
    aligned = quat.align_hemisphere(thigh * signs, ref)
    assert np.all(np.sum(aligned * ref, axis=-1) >= 0)
    assert np.all(np.linalg.norm(np.diff(aligned, axis=0), axis=-1) < 0.1)
    # broadcasting a per-joint reference over frames
    q = random_quats(40, 8).reshape(10, 4, 4)
    refs = random_quats(4, 9)
    out = quat.align_hemisphere(q, refs)
    assert out.shape == q.shape and np.all(np.sum(out * refs, axis=-1) >= 0)
    assert same_rotation(out, q)


def test_make_continuous_removes_sign_jumps() -> None:
    t = np.linspace(0, 4 * np.pi, 200)
    q = quat.from_axis_angle([0, 1, 0], t)  # passes w = 0 several times
    flipped = q * np.where(np.random.default_rng(10).random(200) < 0.5, -1.0, 1.0)[:, None]
    cont = quat.make_continuous(flipped)
    np.testing.assert_allclose(cont[0], flipped[0])
    assert np.all(np.sum(cont[1:] * cont[:-1], axis=-1) > 0)
    assert same_rotation(cont, q)
    two = np.stack([flipped, flipped], axis=1)  # (n, joints, 4)
    np.testing.assert_allclose(quat.make_continuous(two)[:, 1], cont)


def test_mean_quaternion() -> None:
    base = quat.from_axis_angle([0.2, 1, 0.3], 2.9)
    rng = np.random.default_rng(11)
    noise = quat.exp(rng.normal(scale=0.05, size=(500, 3)))
    samples = quat.multiply(base, noise) * np.where(rng.random(500) < 0.5, -1, 1)[:, None]
    m = quat.mean_quaternion(samples)
    assert quat.geodesic_angle(m, base) < 0.01
    a, b = quat.from_axis_angle([0, 0, 1], 0.0), quat.from_axis_angle([0, 0, 1], 1.0)
    m2 = quat.mean_quaternion(np.stack([a, -b]), weights=[3, 1])
    assert (
        quat.geodesic_angle(m2, quat.slerp(a, b, 0.25)) < 0.03
    )  # chordal mean ≈ geodesic for small spreads
    per_joint = quat.mean_quaternion(samples.reshape(100, 5, 4))
    assert per_joint.shape == (5, 4)


def test_swing_twist_and_remove_heading() -> None:
    q = random_quats(100, 12)
    up = np.array([0.0, 1.0, 0.0])
    swing, twist = quat.swing_twist(q, up)
    assert same_rotation(quat.multiply(swing, twist), q)
    np.testing.assert_allclose(twist[:, [1, 3]], 0, atol=1e-15)
    np.testing.assert_allclose(swing[:, 1:] @ up, 0, atol=1e-12)  # swing axis is horizontal
    tilt = quat.remove_heading(q)
    head = quat.heading(q)
    assert same_rotation(quat.multiply(head, tilt), q)
    np.testing.assert_allclose(tilt[:, 2], 0, atol=1e-12)  # no component about Y
    # gravity in the body frame is unchanged: the accelerometers cannot tell tilt from root
    g = np.array([0, -9.81, 0])
    np.testing.assert_allclose(
        quat.rotate(quat.conjugate(tilt), g), quat.rotate(quat.conjugate(q), g), atol=1e-12
    )
    # a pure heading change leaves the tilt alone
    yaw = quat.from_axis_angle(up, 1.3)
    np.testing.assert_allclose(quat.remove_heading(quat.multiply(yaw, q)), tilt, atol=1e-12)
    assert quat.heading_free is quat.remove_heading
