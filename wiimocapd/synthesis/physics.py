"""Accelerometer physics for virtual sensors: specific force in each device's own frame.

An accelerometer measures specific force, the acceleration it undergoes minus gravity:
``f = R_s^T (p'' - g_vec)`` with ``g_vec = -9.80665 m/s^2 * up``. At rest it reads +1 g along
world up; in free fall it reads 0; swung on a bone it also feels the centripetal term. See
docs/sensors.md. Positions come from forward kinematics of mocap; ``p''`` is the second derivative
of a cubic spline through the sensor's positions at the mocap frame times, which is smooth
(continuous, piecewise linear) and can be evaluated at any device time (the simulated Wii Remote
reports at ~100 Hz, not at the mocap rate).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.interpolate import CubicSpline
from scipy.spatial.transform import Rotation, Slerp

from ..layout import SensorLayout

STANDARD_GRAVITY = 9.80665  # m/s^2 (CGPM 1901)


def _wxyz_to_rot(q: NDArray[np.float64]) -> Rotation:
    q = np.asarray(q, dtype=np.float64)
    return Rotation.from_quat(q[..., [1, 2, 3, 0]].reshape(-1, 4))


def mounting_rotations(layout: SensorLayout, joint_names: Sequence[str],
                       offsets: NDArray[np.float64]) -> NDArray[np.float64]:
    """Device-to-bone rotation matrices, from the rest pose (all local rotations identity).

    Parameters
    ----------
    joint_names : sequence of str
        Joint names of the skeleton the pose is expressed in.
    offsets : ndarray of shape (n_joints, 3)
        Each joint's offset from its parent in the parent's frame.

    Returns
    -------
    ndarray of shape (n_sensors, 3, 3)
        Columns are the device X, Y, Z axes in the bone (``joint``) frame.
    """
    names = list(joint_names)
    out = np.empty((len(layout), 3, 3))
    for i, s in enumerate(layout.sensors):
        bone = np.asarray(offsets[names.index(s.child)], dtype=np.float64)
        y = bone / np.linalg.norm(bone)
        face = np.asarray(s.face, dtype=np.float64)
        z = face - face.dot(y) * y
        if np.linalg.norm(z) < 1e-6:  # face along the bone: pick any perpendicular
            z = np.cross(y, [1.0, 0.0, 0.0] if abs(y[0]) < 0.9 else [0.0, 0.0, 1.0])
        z /= np.linalg.norm(z)
        x = np.cross(y, z)
        out[i] = np.stack([x, y, z], axis=1)
    return out


@dataclass
class SensorTrack:
    """Sensor poses over time, evaluable at any time as specific force in g.

    Attributes
    ----------
    t_frames : ndarray of shape (n_frames,)
        Mocap frame times in seconds.
    positions_m : ndarray of shape (n_frames, n_sensors, 3)
        Sensor positions in metres, world axes.
    rotations : ndarray of shape (n_frames, n_sensors, 4)
        Sensor orientations (device to world) as ``[w, x, y, z]``.
    up : ndarray of shape (3,)
        World up.
    """

    t_frames: NDArray[np.float64]
    positions_m: NDArray[np.float64]
    rotations: NDArray[np.float64]
    up: NDArray[np.float64]

    def __post_init__(self) -> None:
        n_frames, n_sensors = self.positions_m.shape[:2]
        if n_frames < 4:
            raise ValueError(f"expected at least 4 frames, got {n_frames}")
        self._spline = CubicSpline(
            self.t_frames, self.positions_m, axis=0
        )  # not-a-knot: exact for constant acceleration
        self._acc = self._spline.derivative(2)
        self._slerps = [Slerp(self.t_frames, _wxyz_to_rot(self.rotations[:, k]))
                        for k in range(n_sensors)]

    @property
    def n_sensors(self) -> int:
        return int(self.positions_m.shape[1])

    @property
    def duration_s(self) -> float:
        return float(self.t_frames[-1] - self.t_frames[0])

    def acceleration_world(self, t: NDArray[np.float64]) -> NDArray[np.float64]:
        """Kinematic acceleration ``p''`` in m/s^2, shape (n_times, n_sensors, 3).

        Outside the take the first or last pose is held still, so the acceleration is zero.
        """
        t = np.atleast_1d(np.asarray(t, dtype=np.float64))
        acc = np.asarray(self._acc(np.clip(t, self.t_frames[0], self.t_frames[-1])))
        outside = (t < self.t_frames[0]) | (t > self.t_frames[-1])
        if outside.any():
            acc[outside] = 0.0
        return acc

    def specific_force_g(self, t: NDArray[np.float64] | float) -> NDArray[np.float64]:
        """Specific force in each device's own axes, in g; shape (n_times, n_sensors, 3)."""
        t = np.atleast_1d(np.asarray(t, dtype=np.float64))
        tt = np.clip(t, self.t_frames[0], self.t_frames[-1])
        f_world = (self.acceleration_world(t) + STANDARD_GRAVITY * self.up) / STANDARD_GRAVITY
        out = np.empty_like(f_world)
        for k, slerp in enumerate(self._slerps):
            out[:, k] = slerp(tt).inv().apply(f_world[:, k])
        return out


def sensor_track(t_frames: NDArray[np.float64], global_positions_m: NDArray[np.float64],
                 global_rotations: NDArray[np.float64], joint_names: Sequence[str],
                 offsets: NDArray[np.float64], layout: SensorLayout,
                 mount_error: NDArray[np.float64] | None = None,
                 up: Sequence[float] = (0.0, 1.0, 0.0)) -> SensorTrack:
    """Place the layout's sensors on a posed skeleton.

    Parameters
    ----------
    t_frames : ndarray of shape (n_frames,)
    global_positions_m : ndarray of shape (n_frames, n_joints, 3)
        Joint positions from forward kinematics, in metres.
    global_rotations : ndarray of shape (n_frames, n_joints, 4)
        Joint orientations ``[w, x, y, z]`` (joint frame to world).
    joint_names, offsets
        The skeleton (offsets in any unit: only their directions are used).
    mount_error : ndarray of shape (n_sensors, 3, 3), optional
        Extra device rotation per sensor (strap misalignment), applied in the device frame.
    """
    names = list(joint_names)
    mounts = mounting_rotations(layout, names, offsets)
    if mount_error is not None:
        mounts = mounts @ mount_error
    n_frames = global_positions_m.shape[0]
    pos = np.empty((n_frames, len(layout), 3))
    rot = np.empty((n_frames, len(layout), 4))
    for k, s in enumerate(layout.sensors):
        j, c = names.index(s.joint), names.index(s.child)
        r_joint = _wxyz_to_rot(global_rotations[:, j])
        r_sensor = r_joint * Rotation.from_matrix(mounts[k])
        face_world = r_sensor.apply([0.0, 0.0, 1.0])
        p_j, p_c = global_positions_m[:, j], global_positions_m[:, c]
        pos[:, k] = p_j + s.fraction * (p_c - p_j) + s.standoff_m * face_world
        q = r_sensor.as_quat()
        rot[:, k] = q[:, [3, 0, 1, 2]]
    return SensorTrack(np.asarray(t_frames, dtype=np.float64), pos, rot,
                       np.asarray(up, dtype=np.float64) / np.linalg.norm(up))
