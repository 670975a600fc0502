"""Left-right mirrored takes: twice the motion variety for training (a right-hand wave becomes a
left-hand wave).

The whole performance is reflected in the world plane x = 0 and left and right joints swap. For
joint j with mirror partner s(j), the new orientation is ``G'_j = M G_s(j) C_j`` with M the world
reflection and C_j a fixed reflection of the joint's own frame that maps its bone offsets onto
its partner's (``C_j o_k = o_s(k)`` for every child k), so that ``G'`` is a proper rotation and the
skeleton's own offsets reproduce the mirrored positions. Local rotations follow as
``L'_j = C_p(j) L_s(j) C_j``. Where the offsets leave C_j ambiguous (a bone along one axis, a
leaf), the candidate whose mirrored rotations are closest on average to the joint's own is taken.
"""

from __future__ import annotations

import numpy as np

from ..skeleton import quat
from ..skeleton.jointset import Pose
from .takes import Take

M_WORLD = np.diag([-1.0, 1.0, 1.0])
_CANDIDATES = [np.diag(d) for d in ([-1.0, 1, 1], [1.0, -1, 1], [1.0, 1, -1], [-1.0, -1, -1])]


def mirror_partner(name: str) -> str:
    """``UpperArm_L`` <-> ``UpperArm_R``; centre joints are their own partners."""
    if name.endswith("_L"):
        return name[:-2] + "_R"
    if name.endswith("_R"):
        return name[:-2] + "_L"
    return name


class MirrorError(ValueError):
    """The skeleton is not left-right symmetric enough to mirror."""


def mirror_take(take: Take, tolerance_m: float = 0.01) -> Take:
    """The take reflected left-right (see the module docstring)."""
    sk = take.skeleton
    names = list(sk.names)
    part = [names.index(mirror_partner(n)) for n in names]
    children: list[list[int]] = [[] for _ in names]
    for j, p in enumerate(sk.parents):
        if p >= 0:
            children[p].append(j)
    L = quat.to_matrix(take.pose.local_rotations)  # (n, J, 3, 3)
    C = [np.eye(3)] * len(names)
    out = np.empty_like(L)
    for j in range(len(names)):  # parents come first
        p = sk.parents[j]
        Cp = M_WORLD if p < 0 else C[p]
        src = L[:, part[j]]
        fits = []
        for cand in _CANDIDATES:
            err = 0.0
            for k in children[j]:
                err = max(err, float(np.linalg.norm(cand @ sk.offsets[k] - sk.offsets[part[k]])))
            fits.append(err)
        ok = [c for c, e in zip(_CANDIDATES, fits) if e <= tolerance_m]
        if not ok:
            raise MirrorError(f"joint {names[j]}: no reflection maps its bones onto "
                              f"{names[part[j]]}'s (best {min(fits):.3f} m)")
        own = quat.mean_quaternion(take.pose.local_rotations[:, j], axis=0)
        best, best_d = ok[0], np.inf
        for cand in ok:
            q = quat.from_matrix(Cp @ src @ cand)
            mean = quat.mean_quaternion(q, axis=0)
            d = float(quat.geodesic_angle(mean, own))
            if d < best_d:
                best, best_d = cand, d
        C[j] = best
        out[:, j] = Cp @ src @ best
    q = quat.make_continuous(quat.normalize(quat.from_matrix(out)), axis=0)
    root = take.pose.root_position @ M_WORLD.T
    pose = Pose(take.pose.jointset, q, root, take.pose.frame_time_s)
    return take.with_pose(pose, "+mirror")


def mirror_positions_check(take: Take, mirrored: Take) -> float:
    """Largest distance (m) between the mirrored take's joints and the reflected original's."""
    gp, _ = take.global_pose()
    gm, _ = mirrored.global_pose()
    names = list(take.skeleton.names)
    part = [names.index(mirror_partner(n)) for n in names]
    want = gp[:, part] @ M_WORLD.T
    return float(np.abs(gm - want).max())


__all__ = ["mirror_take", "mirror_partner", "MirrorError", "mirror_positions_check"]
