"""A take preceded by the mounting calibration, as a person wearing the remotes performs it.

The performer stands, holds A+B on one remote for 2.4 s, then follows the guided sequence's
schedule (:mod:`wiimocapd.mounting.sequence`): the still poses of
:mod:`wiimocapd.mounting.poses`, each reached well inside its prepare time and held past its hold
window, then eases into the take. Poses are built on the skeleton by setting each limb bone's
orientation so its nominal strap frame is where the pose puts it, in the body axes of the take's
first frame (hips give left, world Y is up); every pose is off the template by a per-session
random amount, as no person holds the instructions exactly (``pose_sd_deg`` per axis, and the
arms' elevation and the squat's depth vary by ``depth_sd_deg``, which only changes the angle
between the poses, not the roll the estimate takes from it). The ground truth is the whole
extended take, so it covers every frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from ..mounting.poses import POSES, CalibrationPose, device_axes
from ..mounting.sequence import TRIGGER_BUTTONS, TRIGGER_HOLD_S, SequenceTiming
from ..skeleton import quat
from ..skeleton.jointset import Pose
from ..skeleton.kinematics import forward_kinematics
from ..layout import SensorLayout
from .physics import mounting_rotations
from .strike import _smooth, ease_ends
from .takes import Take

PRESS_AT_S = 0.5
PRESS_S = 2.4
#: Time from the first report of the press to the tick that starts the sequence, as the stage
#: sees it (2 s hold, at most a tick and a report latency more).
TRIGGER_DELAY_S = TRIGGER_HOLD_S + 0.03
MOVE_S = 1.5
MARGIN_S = 0.4


@dataclass(frozen=True)
class CalibrationScript:
    """When and where the performer pressed the buttons, in take (mocap) time."""

    slot: int
    press_from_s: float
    press_to_s: float
    buttons: int = TRIGGER_BUTTONS
    prefix_s: float = 0.0  # where the take itself starts

    def buttons_at(self, slot: int, t: float) -> int:
        return self.buttons if slot == self.slot and \
            self.press_from_s <= t < self.press_to_s else 0


def _body_axes(take: Take, frame: int) -> NDArray[np.float64]:
    """World directions of body left, up, forward (columns) from the hips of ``frame``."""
    names = list(take.skeleton.names)
    gp, _ = forward_kinematics(take.skeleton, take.pose.root_position[frame][None],
                               take.pose.local_rotations[frame][None])
    up = np.array([0.0, 1.0, 0.0])
    left = gp[0, names.index("UpperLeg_L")] - gp[0, names.index("UpperLeg_R")]
    left = left - left.dot(up) * up
    left /= np.linalg.norm(left)
    return np.stack([left, up, np.cross(left, up)], axis=1)


def _to_rot(q: NDArray[np.float64]) -> Rotation:
    return Rotation.from_quat(np.asarray(q)[..., [1, 2, 3, 0]])


def _to_q(r: Rotation) -> NDArray[np.float64]:
    return np.asarray(r.as_quat())[..., [3, 0, 1, 2]]


def posed_frame(take: Take, layout: SensorLayout, pose: CalibrationPose,
                rng: np.random.Generator, pose_sd_deg: float = 3.0,
                depth_sd_deg: float = 6.0, frame: int = 0
                ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Local rotations and root position of ``take``'s ``frame`` with the limbs in ``pose``."""
    sk = take.skeleton
    names = list(sk.names)
    local = take.pose.local_rotations[frame].copy()
    root = take.pose.root_position[frame].copy()
    body = _body_axes(take, frame)
    mounts = mounting_rotations(layout, names, sk.offsets)
    _, gr = forward_kinematics(sk, root[None], local[None])
    glob = {j: _to_rot(gr[0, j]) for j in range(len(names))}
    left_w = body[:, 0]
    depth = {}
    for s in layout.sensors:
        target = body @ device_axes(s.name, pose)  # nominal device axes in world
        key = s.slot  # one depth per limb: arm raised / knees bent together
        if key not in depth:
            depth[key] = rng.normal(0.0, np.deg2rad(depth_sd_deg))
        side = -1.0 if s.name.endswith("_r") else 1.0
        wobble = Rotation.from_rotvec(left_w * depth[key] * side) * Rotation.from_rotvec(
            rng.normal(0.0, np.deg2rad(pose_sd_deg), 3))
        device_world = wobble * Rotation.from_matrix(target)
        glob[names.index(s.joint)] = device_world * Rotation.from_matrix(mounts[
            layout.index(s.name)]).inv()
    # locals in skeleton order: every joint keeps its global where set, else its local
    out = local.copy()
    new_glob: dict[int, Rotation] = {}
    limb_joints = {names.index(s.joint) for s in layout.sensors}
    for j in range(len(names)):
        p = sk.parents[j]
        if j in limb_joints:
            g = glob[j]
            out[j] = _to_q(new_glob[p].inv() * g) if p >= 0 else _to_q(g)
            new_glob[j] = g
        else:
            r_local = _to_rot(local[j])
            new_glob[j] = (new_glob[p] * r_local) if p >= 0 else r_local
    # keep the feet on the floor: lower the root by what the squat shortened the legs
    gp0, _ = forward_kinematics(sk, root[None], local[None])
    gp1, _ = forward_kinematics(sk, root[None], out[None])
    feet = [names.index("Foot_L"), names.index("Foot_R")]
    root = root - np.array([0.0, gp1[0, feet, 1].min() - gp0[0, feet, 1].min(), 0.0])
    return quat.normalize(out), root


def add_calibration_poses(take: Take, layout: SensorLayout, rng: np.random.Generator, *,
                          timing: SequenceTiming | None = None, slot: int | None = None,
                          fidget: str | None = None, pose_sd_deg: float = 3.0,
                          depth_sd_deg: float = 6.0) -> tuple[Take, CalibrationScript]:
    """``take`` eased in after the calibration sequence; and when the buttons were pressed.

    ``fidget`` names a sensor whose bone keeps swinging (±12° at 1.5 Hz) through the whole
    sequence: a performer who did not hold still (tests of the refusal).
    """
    timing = timing or SequenceTiming()
    take = ease_ends(take)
    rate = take.rate_hz
    press_slot = int(rng.integers(0, 4)) if slot is None else slot
    t_trig = PRESS_AT_S + TRIGGER_DELAY_S
    step = timing.prepare_s + timing.hold_s
    keys: list[tuple[float, NDArray[np.float64], NDArray[np.float64]]] = []
    first_q, first_p = posed_frame(take, layout, POSES[0], rng, pose_sd_deg, depth_sd_deg)
    keys.append((0.0, first_q, first_p))
    for k, pose in enumerate(POSES):
        start = t_trig + k * step  # prepare of pose k
        q, p = (first_q, first_p) if k == 0 else posed_frame(take, layout, pose, rng,
                                                            pose_sd_deg, depth_sd_deg)
        if k > 0:
            keys.append((start + 0.3, keys[-1][1], keys[-1][2]))  # still until the cue
            keys.append((start + 0.3 + MOVE_S, q, p))
    end = t_trig + len(POSES) * step + MARGIN_S
    keys.append((end, keys[-1][1], keys[-1][2]))
    keys.append((end + MOVE_S, take.pose.local_rotations[0], take.pose.root_position[0]))
    n = round(keys[-1][0] * rate)
    t = np.arange(n) / rate
    q_out = np.empty((n, *first_q.shape))
    p_out = np.empty((n, 3))
    for i, ti in enumerate(t):
        k = max(j for j in range(len(keys)) if keys[j][0] <= ti + 1e-12)
        if k == len(keys) - 1:
            q_out[i], p_out[i] = keys[k][1], keys[k][2]
            continue
        t0, q0, p0 = keys[k]
        t1, q1, p1 = keys[k + 1]
        s = float(_smooth(np.array((ti - t0) / (t1 - t0))))
        q_out[i] = quat.slerp(q0, quat.align_hemisphere(q1, q0), np.array(s))
        p_out[i] = p0 * (1 - s) + p1 * s
    if fidget is not None:
        spec = layout.sensors[layout.index(fidget)]
        j = list(take.skeleton.names).index(spec.joint)
        swing = np.deg2rad(12.0) * np.sin(2 * np.pi * 1.5 * t)
        axis = np.array([0.0, 0.0, 1.0])
        q_out[:, j] = quat.multiply(q_out[:, j], quat.from_axis_angle(axis, swing))
    q_all = quat.make_continuous(np.concatenate([q_out, take.pose.local_rotations]), axis=0)
    p_all = np.concatenate([p_out, take.pose.root_position])
    extended = Pose(take.pose.jointset, q_all, p_all, take.pose.frame_time_s)
    script = CalibrationScript(press_slot, PRESS_AT_S, PRESS_AT_S + PRESS_S, prefix_s=n / rate)
    return take.with_pose(extended, "+calibration"), script
