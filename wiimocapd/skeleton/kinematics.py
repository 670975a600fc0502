"""Skeletons, motions as local quaternions, forward kinematics, BVH conversion and resampling.

Conventions:

* Quaternions ``[w, x, y, z]`` (see ``quat``); local rotation of joint j maps joint-frame vectors to
  the parent frame. ``G_j = G_parent ⊗ L_j`` and ``p_j = p_parent + rotate(G_parent, t_j)`` where
  ``t_j`` is the joint's local translation: its OFFSET, or per frame the values of its position
  channels where it has them (an axis without a channel keeps the OFFSET component).
* The root's position is its translation in world coordinates (root position channels override the
  root OFFSET like everywhere else; a root without position channels sits at its OFFSET).
* BVH rotation channels are composed in the listed order: ``Zrotation Xrotation Yrotation`` is
  ``R = Rz @ Rx @ Ry`` (intrinsic ZXY), whatever the order and even with repeated axes. Degrees in
  files, radians nowhere: everything here is quaternions.
* Units are the clip's (cm for the shared database); the world is Y up for BVH.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.interpolate import CubicSpline

from wiimocapd.skeleton import quat
from wiimocapd.skeleton.bvh import BVHClip, BVHJoint, read_bvh
from wiimocapd.skeleton.skeleton import Skeleton

__all__ = [
    "Skeleton",
    "Motion",
    "clip_to_motion",
    "motion_to_clip",
    "forward_kinematics",
    "resample",
    "is_tpose_first_frame",
    "drop_tpose_frame",
    "load_motion",
    "skeleton_from_clip",
]

_AXIS = {"X": 0, "Y": 1, "Z": 2}


@dataclass(eq=False)
class Motion:
    """A clip as quaternions: root position plus local rotations per frame."""

    skeleton: Skeleton
    frame_time_s: float
    root_position: NDArray[np.float64]
    """Shape (n_frames, 3): world position of joint 0, clip units."""
    local_rotations: NDArray[np.float64]
    """Shape (n_frames, n_joints, 4), ``[w, x, y, z]``."""
    local_translations: NDArray[np.float64] | None = None
    """Shape (n_frames, n_joints, 3) or None (= skeleton offsets); row 0 unused (root_position)."""

    def __post_init__(self) -> None:
        self.root_position = np.asarray(self.root_position, dtype=np.float64)
        self.local_rotations = np.asarray(self.local_rotations, dtype=np.float64)
        n, j = self.root_position.shape[0], self.skeleton.n_joints
        if self.root_position.shape != (n, 3):
            raise ValueError(
                f"root_position must have shape (n_frames, 3), got {self.root_position.shape}"
            )
        if self.local_rotations.shape != (n, j, 4):
            raise ValueError(
                f"local_rotations must have shape ({n}, {j}, 4), got {self.local_rotations.shape}"
            )
        if self.local_translations is not None:
            self.local_translations = np.asarray(self.local_translations, dtype=np.float64)
            if self.local_translations.shape != (n, j, 3):
                raise ValueError(
                    f"local_translations must have shape ({n}, {j}, 3), "
                    f"got {self.local_translations.shape}"
                )
        if not (np.isfinite(self.frame_time_s) and self.frame_time_s > 0):
            raise ValueError(f"frame_time_s must be positive, got {self.frame_time_s}")

    @property
    def n_frames(self) -> int:
        """Number of frames."""
        return int(self.root_position.shape[0])

    @property
    def rate_hz(self) -> float:
        """Frames per second."""
        return 1.0 / self.frame_time_s

    def translations(self) -> NDArray[np.float64]:
        """Per-frame local translations, shape (n_frames, n_joints, 3), root row = root_position."""
        if self.local_translations is None:
            t = np.broadcast_to(
                self.skeleton.offsets, (self.n_frames, self.skeleton.n_joints, 3)
            ).copy()
        else:
            t = self.local_translations.copy()
        t[:, 0] = self.root_position
        return t

    def global_pose(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """``forward_kinematics`` of this motion: (positions (n, J, 3), rotations (n, J, 4))."""
        return forward_kinematics(
            self.skeleton, self.root_position, self.local_rotations, self.local_translations
        )

    def slice(self, start: int | None = None, stop: int | None = None) -> Motion:
        """Frames ``start:stop`` as a new Motion (arrays copied)."""
        s = slice(start, stop)
        lt = None if self.local_translations is None else self.local_translations[s].copy()
        return Motion(self.skeleton, self.frame_time_s, self.root_position[s].copy(),
                      self.local_rotations[s].copy(), lt)


def skeleton_from_clip(clip: BVHClip) -> Skeleton:
    """Skeleton (names, parents, OFFSETs, End Sites) of a parsed BVH clip."""
    return Skeleton(
        names=tuple(j.name for j in clip.joints),
        parents=tuple(j.parent for j in clip.joints),
        offsets=np.array([j.offset for j in clip.joints], dtype=np.float64).reshape(-1, 3),
        end_sites=tuple(j.end_site for j in clip.joints),
    )


def clip_to_motion(clip: BVHClip) -> Motion:
    """Convert file channels (degrees, any order, position channels anywhere) to quaternions.

    Parameters
    ----------
    clip : BVHClip

    Returns
    -------
    Motion
        ``local_translations`` is set only if a non-root joint has position channels; for each such
        joint the channel values replace the OFFSET components they cover, per frame.
    """
    sk = skeleton_from_clip(clip)
    n = clip.n_frames
    nj = sk.n_joints
    motion = np.asarray(clip.motion, dtype=np.float64)
    starts = clip.channel_start()
    rot = quat.identity((n, nj))
    trans = np.broadcast_to(sk.offsets, (n, nj, 3)).copy()
    has_nonroot_pos = False
    groups: dict[str, tuple[list[int], list[list[int]]]] = {}
    for j, joint in enumerate(clip.joints):
        rot_cols: list[int] = []
        axes = ""
        for k, ch in enumerate(joint.channels):
            col = int(starts[j]) + k
            if ch.endswith("position"):
                trans[:, j, _AXIS[ch[0]]] = motion[:, col]
                has_nonroot_pos |= j > 0
            else:
                rot_cols.append(col)
                axes += ch[0]
        if len(axes) == 3 and axes[0] != axes[1] and axes[1] != axes[2]:
            idx, cols = groups.setdefault(axes, ([], []))
            idx.append(j)
            cols.append(rot_cols)
        elif axes:
            q = quat.identity(n)
            for col, ax in zip(rot_cols, axes):
                q = quat.multiply(
                    q, quat.from_axis_angle(np.eye(3)[_AXIS[ax]], np.deg2rad(motion[:, col]))
                )
            rot[:, j] = q
    for order, (idx, cols) in groups.items():
        angles = motion[:, np.array(cols)]  # (n, len(idx), 3)
        rot[:, idx] = quat.from_euler(angles, order, intrinsic=True, degrees=True)
    return Motion(
        skeleton=sk,
        frame_time_s=float(clip.frame_time_s),
        root_position=trans[:, 0].copy(),
        local_rotations=rot,
        local_translations=trans if has_nonroot_pos else None,
    )


def forward_kinematics(
    skeleton: Skeleton,
    root_position: ArrayLike,
    local_rotations: ArrayLike,
    local_translations: ArrayLike | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """World positions and orientations of every joint, vectorised over frames.

    ``G_j = G_parent ⊗ L_j``, ``p_j = p_parent + rotate(G_parent, t_j)``.

    Parameters
    ----------
    skeleton : Skeleton
    root_position : array_like, shape (n_frames, 3)
    local_rotations : array_like, shape (n_frames, n_joints, 4)
    local_translations : array_like, shape (n_frames, n_joints, 3), optional
        Per-frame translations replacing ``skeleton.offsets`` (row 0 ignored).

    Returns
    -------
    global_positions : ndarray, shape (n_frames, n_joints, 3)
    global_rotations : ndarray, shape (n_frames, n_joints, 4)
    """
    rp = np.asarray(root_position, dtype=np.float64)
    lr = np.asarray(local_rotations, dtype=np.float64)
    nj = skeleton.n_joints
    if lr.ndim != 3 or lr.shape[1:] != (nj, 4):
        raise ValueError(f"local_rotations must have shape (n_frames, {nj}, 4), got {lr.shape}")
    n = lr.shape[0]
    if rp.shape != (n, 3):
        raise ValueError(f"root_position must have shape ({n}, 3), got {rp.shape}")
    if local_translations is None:
        lt = np.broadcast_to(skeleton.offsets, (n, nj, 3))
    else:
        lt = np.asarray(local_translations, dtype=np.float64)
        if lt.shape != (n, nj, 3):
            raise ValueError(f"local_translations must have shape ({n}, {nj}, 3), got {lt.shape}")
    gpos = np.empty((n, nj, 3))
    grot = np.empty((n, nj, 4))
    gpos[:, 0] = rp
    grot[:, 0] = lr[:, 0]
    for j in range(1, nj):
        p = skeleton.parents[j]
        grot[:, j] = quat.multiply(grot[:, p], lr[:, j])
        gpos[:, j] = gpos[:, p] + quat.rotate(grot[:, p], lt[:, j])
    return gpos, grot


def motion_to_clip(
    motion: Motion,
    channel_order: str = "ZXY",
    with_positions: str = "root",
    path: str = "<motion>",
    tolerance: float = 1e-4,
) -> BVHClip:
    """Euler channels (degrees) for writing a motion as BVH.

    Parameters
    ----------
    motion : Motion
    channel_order : str
        Rotation channel order for every joint, e.g. ``"ZXY"`` (the shared database) or ``"ZYX"``
        (CMU).
    with_positions : {"root", "all", "auto"}
        Which joints get ``Xposition Yposition Zposition``: the root only; every joint; or the root
        plus joints whose translations differ from their OFFSET by more than ``tolerance``.
        ``"root"`` raises ValueError if that would lose such translations.
    path : str
        Stored on the clip.
    tolerance : float
        Clip units, for ``"auto"``/``"root"``.

    Returns
    -------
    BVHClip
        Frame time and OFFSETs from the motion; Euler angles from ``quat.to_euler`` (intrinsic).
    """
    if with_positions not in ("root", "all", "auto"):
        raise ValueError(f"with_positions must be 'root', 'all' or 'auto', got {with_positions!r}")
    sk = motion.skeleton
    order = channel_order.upper()
    quat.from_euler(np.zeros(3), order)  # validates the order
    n, nj = motion.n_frames, sk.n_joints
    trans = motion.translations()
    moved = np.zeros(nj, dtype=bool)
    if motion.local_translations is not None:
        moved = np.any(np.abs(trans - sk.offsets) > tolerance, axis=(0, 2))
    moved[0] = True
    if with_positions == "root" and np.any(moved[1:]):
        names = [sk.names[j] for j in np.flatnonzero(moved) if j > 0]
        raise ValueError(
            f"joints {names} have translations that differ from their OFFSET; "
            "use with_positions='auto'"
        )
    has_pos = np.ones(nj, dtype=bool) if with_positions == "all" else moved
    euler = quat.to_euler(motion.local_rotations, order, intrinsic=True, degrees=True)  # (n, nj, 3)
    joints: list[BVHJoint] = []
    cols: list[NDArray[np.float64]] = []
    rot_names = [f"{a}rotation" for a in order]
    for j in range(nj):
        channels = list(rot_names)
        block = [euler[:, j]]
        if has_pos[j]:
            channels = ["Xposition", "Yposition", "Zposition"] + channels
            block.insert(0, trans[:, j])
        end_site = sk.end_sites[j]
        joints.append(
            BVHJoint(
                name=sk.names[j],
                parent=sk.parents[j],
                offset=sk.offsets[j].copy(),
                channels=channels,
                end_site=None if end_site is None else end_site.copy(),
            )
        )
        cols.extend(block)
    data = np.concatenate(cols, axis=1) if cols else np.zeros((n, 0))
    return BVHClip(joints=joints, frame_time_s=float(motion.frame_time_s), motion=data, path=path)


def _snapped_rate(frame_time_s: float) -> float:
    """Source rate, snapped to an integer Hz within 1e-4 (BVH writes 0.0333333 for 1/30)."""
    rate = 1.0 / frame_time_s
    r = round(rate)
    return float(r) if r > 0 and abs(rate - r) <= 1e-4 * rate else rate


def resample(motion: Motion, rate_hz: float = 60.0) -> Motion:
    """Resample in time: slerp for rotations, cubic spline for translations.

    New frame k sits at time ``k / rate_hz``, from 0 up to the last source frame's time. The source
    rate is snapped to an integer Hz when within 1e-4 (files print 1/30 s as 0.0333333), so e.g.
    30 → 60 Hz puts source frame i exactly at new frame 2i: there rotations are the source ones
    (slerp at t=0) and positions are copied exactly.

    Parameters
    ----------
    motion : Motion
    rate_hz : float
        Target frame rate.

    Returns
    -------
    Motion
        ``frame_time_s = 1 / rate_hz``.
    """
    if not (np.isfinite(rate_hz) and rate_hz > 0):
        raise ValueError(f"rate_hz must be positive, got {rate_hz}")
    n = motion.n_frames
    src_rate = _snapped_rate(motion.frame_time_s)
    if n < 2:
        return replace(motion.slice(), frame_time_s=1.0 / rate_hz)
    n_new = int(np.floor((n - 1) * rate_hz / src_rate + 1e-9)) + 1
    u = np.arange(n_new) * src_rate / rate_hz  # position in source frame units
    i0 = np.minimum(np.floor(u + 1e-9).astype(np.intp), n - 1)
    f = np.clip(u - i0, 0.0, 1.0)
    f[np.abs(f) < 1e-9] = 0.0
    i1 = np.minimum(i0 + 1, n - 1)
    exact = f == 0.0

    q = motion.local_rotations
    rot = quat.slerp(q[i0], q[i1], f[:, None])
    rot[exact] = q[i0[exact]]

    x = np.arange(n, dtype=np.float64)

    def spline(y: NDArray[np.float64]) -> NDArray[np.float64]:
        out = np.asarray(CubicSpline(x, y, axis=0)(u))
        out[exact] = y[i0[exact]]
        return out

    root = spline(motion.root_position)
    lt = None if motion.local_translations is None else spline(motion.local_translations)
    return Motion(motion.skeleton, 1.0 / rate_hz, root, rot, lt)


def is_tpose_first_frame(motion: Motion, rest_tol_deg: float = 5.0, jump_deg: float = 10.0) -> bool:
    """True if frame 0 is a calibration T-pose (as in the CMU BVH conversions) rather than motion.

    Rule: frame 0's non-root local rotations are all within ``rest_tol_deg`` of the rest rotations
    (BVH zero angles = the skeleton's T-pose), frame 1's are not, and the mean non-root change
    from frame 0 to frame 1 is at least ``jump_deg`` (real motion moves well under 10° per joint per
    frame at 30-120 fps on average). The root is ignored: its heading and position are arbitrary.

    Parameters
    ----------
    motion : Motion
    rest_tol_deg, jump_deg : float

    Returns
    -------
    bool
    """
    if motion.n_frames < 2 or motion.skeleton.n_joints < 2:
        return False
    rest = motion.skeleton.rest_rotations[1:]
    lr = motion.local_rotations[:2, 1:]
    d0 = np.rad2deg(quat.geodesic_angle(lr[0], rest))
    d1 = np.rad2deg(quat.geodesic_angle(lr[1], rest))
    jump = np.rad2deg(quat.geodesic_angle(lr[0], lr[1]))
    return bool(
        np.all(d0 <= rest_tol_deg) and not np.all(d1 <= rest_tol_deg) and np.mean(jump) >= jump_deg
    )


def drop_tpose_frame(motion: Motion, rest_tol_deg: float = 5.0, jump_deg: float = 10.0) -> Motion:
    """The motion without its first frame if ``is_tpose_first_frame`` finds a T-pose, else itself.

    Parameters
    ----------
    motion : Motion
    rest_tol_deg, jump_deg : float
        See ``is_tpose_first_frame``.

    Returns
    -------
    Motion
    """
    if is_tpose_first_frame(motion, rest_tol_deg, jump_deg):
        return motion.slice(1, None)
    return motion


def load_motion(path: str | os.PathLike[str], skip_tpose: bool | str = "auto") -> Motion:
    """Read a BVH file as a Motion, dropping a leading T-pose frame (``"auto"``: by the heuristic).

    Parameters
    ----------
    path : str or PathLike
    skip_tpose : {"auto", True, False}
        ``True`` always drops frame 0, ``False`` never, ``"auto"`` uses ``is_tpose_first_frame``.

    Returns
    -------
    Motion
    """
    motion = clip_to_motion(read_bvh(path))
    if skip_tpose == "auto":
        return drop_tpose_frame(motion)
    if skip_tpose is True:
        return motion.slice(1, None)
    if skip_tpose is False:
        return motion
    raise ValueError(f"skip_tpose must be 'auto', True or False, got {skip_tpose!r}")
