"""Add the synchronisation fist strikes of the paper (section 4.2) to a mocap take.

Before and after the action the performer brings both fists together in front of the chest and
strikes them. :func:`add_strikes` prepends and appends such a segment to a take, built from the
take's first (last) pose by two-bone inverse kinematics of both arms: hold still, raise the
fists, swing them together with growing speed, stop dead at contact (the spike), hold, return.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ..skeleton import quat
from ..skeleton.jointset import Pose
from ..skeleton.kinematics import forward_kinematics
from .takes import Take


@dataclass(frozen=True)
class StrikeTiming:
    """Phases of one strike segment, in seconds from its start."""

    hold: float = 0.6
    raise_s: float = 0.6
    swing: float = 0.15
    impact: float = 0.05
    contact: float = 0.3
    lower: float = 0.6
    settle: float = 0.3

    @property
    def contact_at(self) -> float:
        return self.hold + self.raise_s + self.swing + self.impact

    @property
    def duration(self) -> float:
        return self.contact_at + self.contact + self.lower + self.settle


def _shortest_arc(a: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.float64]:
    """Quaternion of the smallest rotation taking unit vector ``a`` to unit vector ``b``."""
    c = np.cross(a, b)
    w = 1.0 + float(np.dot(a, b))
    if w < 1e-9:  # opposite: any perpendicular axis
        axis = np.cross(a, [1.0, 0.0, 0.0])
        if np.linalg.norm(axis) < 1e-6:
            axis = np.cross(a, [0.0, 1.0, 0.0])
        return quat.from_axis_angle(axis / np.linalg.norm(axis), np.pi)
    return quat.normalize(np.array([w, *c]))


def _arm_ik(take: Take, local: NDArray[np.float64], root: NDArray[np.float64], side: str,
            target: NDArray[np.float64], pole: NDArray[np.float64]) -> NDArray[np.float64]:
    """Local rotations of one frame with the ``side`` arm's wrist moved to ``target``."""
    sk = take.skeleton
    names = list(sk.names)
    j_ua, j_la, j_h = (names.index(f"{n}_{side}") for n in ("UpperArm", "LowerArm", "Hand"))
    out = local.copy()
    gp, gr = forward_kinematics(sk, root[None], out[None])
    gp, gr = gp[0], gr[0]
    s, e = gp[j_ua], gp[j_la]
    a = float(np.linalg.norm(sk.offsets[j_la]))
    b = float(np.linalg.norm(sk.offsets[j_h]))
    to_t = target - s
    d = float(np.clip(np.linalg.norm(to_t), 1e-6, (a + b) * 0.999))
    u = to_t / np.linalg.norm(to_t)
    v = (e - s) + pole * 0.1
    v = v - v.dot(u) * u
    v = v / (np.linalg.norm(v) + 1e-12)
    cos_alpha = np.clip((a * a + d * d - b * b) / (2 * a * d), -1.0, 1.0)
    elbow = s + a * (cos_alpha * u + np.sqrt(1.0 - cos_alpha**2) * v)
    wrist = s + d * u
    # upper arm: swing its bone onto shoulder->elbow
    p_ua = sk.parents[j_ua]
    g_ua = gr[j_ua]
    cur = quat.rotate(g_ua, sk.offsets[j_la] / a)
    g_ua_new = quat.multiply(_shortest_arc(cur, (elbow - s) / a), g_ua)
    out[j_ua] = quat.multiply(quat.conjugate(gr[p_ua]), g_ua_new)
    # forearm: swing its bone onto elbow->wrist
    g_la = quat.multiply(g_ua_new, out[j_la])
    cur = quat.rotate(g_la, sk.offsets[j_h] / b)
    g_la_new = quat.multiply(_shortest_arc(cur, (wrist - elbow) / b), g_la)
    out[j_la] = quat.multiply(quat.conjugate(g_ua_new), g_la_new)
    return out


def _strike_keys(take: Take, frame: int, gap_ready_m: float = 0.40,
                 gap_contact_m: float = 0.12) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(ready, contact) local rotations for striking from ``frame``'s pose."""
    sk = take.skeleton
    names = list(sk.names)
    local = take.pose.local_rotations[frame]
    root = take.pose.root_position[frame]
    gp, _ = forward_kinematics(sk, root[None], local[None])
    gp = gp[0]
    up = np.array([0.0, 1.0, 0.0])
    left = gp[names.index("UpperLeg_L")] - gp[names.index("UpperLeg_R")]
    left = left - left.dot(up) * up
    left /= np.linalg.norm(left) + 1e-12
    forward = np.cross(left, up)
    sh_l, sh_r = gp[names.index("UpperArm_L")], gp[names.index("UpperArm_R")]
    centre = (sh_l + sh_r) / 2 + 0.32 * forward - 0.18 * up
    keys = []
    for gap in (gap_ready_m, gap_contact_m):
        q = _arm_ik(take, local, root, "L", centre + left * gap / 2, -up + 0.5 * left)
        q = _arm_ik(take, q, root, "R", centre - left * gap / 2, -up - 0.5 * left)
        keys.append(q)
    return keys[0], keys[1]


def _smooth(s: NDArray[np.float64]) -> NDArray[np.float64]:
    return s * s * (3 - 2 * s)


def strike_segment(take: Take, frame: int, timing: StrikeTiming = StrikeTiming()
                   ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Local rotations and root positions of one strike segment built on ``frame``'s pose."""
    rate = take.rate_hz
    n = int(round(timing.duration * rate))
    t = np.arange(n) / rate
    base = take.pose.local_rotations[frame]
    ready, contact = _strike_keys(take, frame)
    base_a = quat.align_hemisphere(base, ready)
    contact_a = quat.align_hemisphere(contact, ready)
    out = np.empty((n, *base.shape))
    t1 = timing.hold
    t2 = t1 + timing.raise_s
    t3 = t2 + timing.swing
    t3b = t3 + timing.impact
    t4 = t3b + timing.contact
    # swing: accelerate over `swing` covering a fraction `a` of the way, then the fists collide
    # and decelerate uniformly over `impact` (soft tissue: tens of ms) for the rest
    a = timing.swing / (timing.swing + timing.impact)
    v = 2 * a / timing.swing
    t5 = t4 + timing.lower
    for i, ti in enumerate(t):
        if ti < t1:
            q = base_a
        elif ti < t2:
            q = quat.slerp(base_a, ready, _smooth(np.array((ti - t1) / timing.raise_s)))
        elif ti < t3:  # accelerate into the contact
            s = (ti - t2) / timing.swing
            q = quat.slerp(ready, contact_a, np.array(a * s * s))
        elif ti < t3b:  # the impact
            tau = ti - t3
            f = a + v * tau - v * tau * tau / (2 * timing.impact)
            q = quat.slerp(ready, contact_a, np.array(min(f, 1.0)))
        elif ti < t4:
            q = contact_a
        elif ti < t5:
            q = quat.slerp(contact_a, base_a, _smooth(np.array((ti - t4) / timing.lower)))
        else:
            q = base_a
        out[i] = q
    root = np.repeat(take.pose.root_position[frame][None], n, axis=0)
    return out, root


def ease_ends(take: Take, ramp_s: float = 0.6) -> Take:
    """Time-warp the take so it starts from and ends at rest.

    Playback speed ramps from 0 to 1 over ``ramp_s`` at the start (and back to 0 at the end):
    joining a held pose to a clip that starts mid-walk would otherwise be a velocity jump, an
    acceleration spike on every sensor that looks like a strike.
    """
    rate = take.rate_hz
    dur = (take.n_frames - 1) / rate
    ramp = min(ramp_s, dur / 3)
    total = dur + ramp  # each ramp plays ramp/2 of source time in ramp of output time
    t = np.arange(int(np.floor(total * rate)) + 1) / rate
    tau = np.where(t < ramp, t * t / (2 * ramp), t - ramp / 2)
    tail = t > total - ramp
    tt = total - t[tail]
    tau[tail] = dur - tt * tt / (2 * ramp)
    tau = np.clip(tau, 0.0, dur)
    x = tau * rate
    k0 = np.clip(np.floor(x).astype(int), 0, take.n_frames - 2)
    frac = (x - k0)[:, None]
    lr = quat.make_continuous(take.pose.local_rotations, axis=0)
    q = quat.slerp(lr[k0], lr[k0 + 1], frac)
    p = take.pose.root_position
    root = p[k0] * (1 - frac) + p[k0 + 1] * frac
    return take.with_pose(Pose(take.pose.jointset, q, root, take.pose.frame_time_s))


def add_strikes(take: Take, timing: StrikeTiming = StrikeTiming()) -> tuple[Take, list[float]]:
    """The take eased in and out, with a strike segment before and after it, and the two
    contact times (s)."""
    take = ease_ends(take)
    pre_q, pre_p = strike_segment(take, 0, timing)
    post_q, post_p = strike_segment(take, take.n_frames - 1, timing)
    lr = take.pose.local_rotations
    q = np.concatenate([pre_q, lr, post_q])
    p = np.concatenate([pre_p, take.pose.root_position, post_p])
    q = quat.make_continuous(q, axis=0)
    pose = Pose(take.pose.jointset, q, p, take.pose.frame_time_s)
    n_pre = len(pre_q)
    contacts = [timing.contact_at, (n_pre + take.n_frames) / take.rate_hz + timing.contact_at]
    return take.with_pose(pose, "+strike"), contacts
