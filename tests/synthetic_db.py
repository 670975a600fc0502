"""A tiny synthetic Database with a known sensor -> pose relation, for fast model tests."""

from __future__ import annotations

import numpy as np

from wiimocapd.training.dataset import Database
from wiimocapd.layout import DEFAULT_LAYOUT
from wiimocapd.skeleton import quat
from wiimocapd.skeleton.canonical import canonical_body
from wiimocapd.skeleton.kinematics import Skeleton
from wiimocapd.skeleton.jointset import JOINTS_18


def skeleton() -> Skeleton:
    """The canonical body: poses here are canonical, so models trained on them convert nothing."""
    return canonical_body(JOINTS_18.joints, JOINTS_18.parents)


def synthetic_db(n_clips: int = 4, frames: int = 150, seed: int = 0,
                 near_180: bool = False) -> Database:
    """Each joint rotates about a fixed axis by an angle that is a smooth function of time;
    the 8 sensors read gravity rotated by a linear mix of those angles (a learnable map)."""
    rng = np.random.default_rng(seed)
    J = JOINTS_18.n_joints
    axes = rng.normal(size=(J, 3))
    mix = rng.normal(size=(8, 3, 3)) * 0.5
    angles = np.full(J, np.pi if near_180 else 0.3)
    angles[0] = 0.3  # an upside-down root has no well-defined heading to remove
    base = quat.from_axis_angle(rng.normal(size=(J, 3)), angles)
    coupling = rng.normal(size=(3, J)) * 0.4
    parts = []
    for c in range(n_clips):
        t = np.arange(frames) / 60.0
        phase = rng.uniform(0, 2 * np.pi, size=3)
        drive = np.stack([np.sin(2 * np.pi * (0.3 + 0.2 * k) * t + phase[k]) for k in range(3)], 1)
        ang = drive @ coupling  # (n, J)
        q = quat.multiply(base[None], quat.from_axis_angle(np.broadcast_to(axes, (frames, J, 3)),
                                                           ang))
        q[:, 0] = quat.remove_heading(q[:, 0])
        g = np.einsum("sij,nj->nsi", mix, drive)
        g[:, :, 2] += 1.0
        g += rng.normal(0, 0.01, size=g.shape)
        parts.append((g.reshape(frames, 24), q, np.full(frames, c, np.int32)))
    X = np.concatenate([p[0] for p in parts]).astype(np.float32)
    Q = np.concatenate([p[1] for p in parts]).astype(np.float32)
    clip = np.concatenate([p[2] for p in parts])
    n = len(X)
    clips = [{"name": f"synthetic_{c}", "sha256": "0" * 64, "frames": frames} for c in
             range(n_clips)]
    return Database(X, np.ones((n, 8), bool), Q, np.zeros((n, 3), np.float32), clip, skeleton(),
                    DEFAULT_LAYOUT, clips, "clean", seed)
