"""Accelerometer physics: rest reads +1 g up, free fall 0, swings feel the centripetal term."""

import numpy as np
import pytest

from wiimocapd.layout import SensorLayout, SensorSpec
from wiimocapd.synthesis.physics import STANDARD_GRAVITY, mounting_rotations, sensor_track

NAMES = ["A", "B"]
OFFSETS = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]])  # bone A->B along +X, 1 unit
LAYOUT = SensorLayout("test", (SensorSpec("s", "remote", 0, "A", "B", fraction=0.5,
                                          face=(0.0, 1.0, 0.0), standoff_m=0.0),))


def _identity(n):
    q = np.zeros((n, 2, 4))
    q[..., 0] = 1.0
    return q


def test_mount_axes_follow_bone_and_face():
    m = mounting_rotations(LAYOUT, NAMES, OFFSETS)[0]
    np.testing.assert_allclose(m[:, 1], [1, 0, 0])  # device Y along the bone
    np.testing.assert_allclose(m[:, 2], [0, 1, 0])  # device Z = face
    np.testing.assert_allclose(np.linalg.det(m), 1.0)


def test_rest_reads_one_g_up():
    t = np.arange(30) / 30
    pos = np.zeros((30, 2, 3))
    pos[:, 1] = [1.0, 0.0, 0.0]
    track = sensor_track(t, pos, _identity(30), NAMES, OFFSETS, LAYOUT)
    f = track.specific_force_g(np.linspace(0, t[-1], 50))
    # world up (+Y) is the device's face axis +Z
    np.testing.assert_allclose(f[:, 0], np.tile([0.0, 0.0, 1.0], (50, 1)), atol=1e-9)


def test_free_fall_reads_zero():
    t = np.arange(40) / 60
    drop = -0.5 * STANDARD_GRAVITY * t**2
    pos = np.zeros((40, 2, 3))
    pos[:, :, 1] = drop[:, None]
    pos[:, 1, 0] = 1.0
    track = sensor_track(t, pos, _identity(40), NAMES, OFFSETS, LAYOUT)
    f = track.specific_force_g(np.linspace(0.05, 0.6, 20))
    np.testing.assert_allclose(f, 0.0, atol=1e-9)


def test_swing_gives_centripetal_term():
    # bone A->B spins about world Y (vertical) at omega: the sensor at r=0.5 m feels w^2 r inwards
    omega, r = 2 * np.pi, 0.5
    t = np.arange(0, 2, 1 / 240)
    ang = omega * t
    q = _identity(len(t))
    q[:, 0] = np.stack([np.cos(ang / 2), 0 * ang, np.sin(ang / 2), 0 * ang], axis=1)
    q[:, 1] = q[:, 0]
    pos = np.zeros((len(t), 2, 3))
    pos[:, 1] = np.stack([np.cos(ang), 0 * ang, -np.sin(ang)], axis=1)
    track = sensor_track(t, pos, q, NAMES, OFFSETS, LAYOUT)
    f = track.specific_force_g(np.linspace(0.5, 1.5, 25))[:, 0]
    # device Y points outwards along the bone: centripetal acceleration is -w^2 r along Y
    np.testing.assert_allclose(f[:, 1], -omega**2 * r / STANDARD_GRAVITY, rtol=1e-3)
    np.testing.assert_allclose(f[:, 2], 1.0, atol=1e-6)  # gravity still on the face axis
    np.testing.assert_allclose(f[:, 0], 0.0, atol=1e-3)


def test_too_few_frames():
    with pytest.raises(ValueError, match="at least 4 frames"):
        sensor_track(np.arange(3.0), np.zeros((3, 2, 3)) + [[0, 0, 0], [1, 0, 0]],
                     _identity(3), NAMES, OFFSETS, LAYOUT)
