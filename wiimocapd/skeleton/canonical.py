"""The canonical pose space: one humanoid T-pose every pose is read, learned, scored and sent in.

The canonical rest is the VRM / Unity humanoid convention in this project's right-handed BVH
world: Y up, the body facing +Z, its left arm along +X and right arm along -X, legs along -Y,
feet pointing +Z, every joint frame aligned with the world axes in that pose (rest rotations
identity). A canonical local rotation of a joint is its rotation relative to that T-pose.

A source skeleton (a joint-set skeleton from any BVH convention) is mapped once, per joint, by
its *rest offset* ``A_j`` (``Skeleton.rest_offsets``): the rotation from the canonical frame of
the segment to the source joint's frame. For every frame of a motion ``G_canonical_j =
G_source_j ⊗ A_j``, so local rotations convert as ``L_c = A_p* ⊗ L_s ⊗ A_j`` (``p`` the
parent; the root's world frame is shared: ``L_c = L_s ⊗ A_root``) and back exactly. Joint
positions do not change: the canonical skeleton (:func:`canonical_skeleton`) has the source's
offsets expressed in the canonical frames.

The rest offsets come from a *reference pose* of the source skeleton (:func:`rest_offsets`):
its bind pose (every rotation at rest) when that is a body pose — a T-pose or an A-pose, as in
the CMU conversions, Mixamo, MotionBuilder or VRM rigs, so a new skeleton needs only its name
map — or a stance recorded with the convention when the bind pose is not a body pose. The
shipped (Bandai Namco) skeleton is such a case: its bind pose lays every bone along ±X (a Maya
rig with the joint orients folded into the channels: with every rotation at identity the spine,
the left arm and the left leg all point along +X), so its convention carries a neutral standing
stance (:data:`STANCES`). In the reference pose each segment's canonical frame is defined by
anatomy: the pelvis by the hips→spine direction and the line between the hip joints, the chest
by chest→neck and the line between the shoulders, every other segment by the smallest rotation
(no twist) from its parent's frame that points it along its bone. In the bind T-pose of the CMU
skeletons that gives (nearly) the identity; for the Bandai stance, arms hanging with palms to
the thighs, it gives the T-pose with palms down.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
from numpy.typing import ArrayLike, NDArray

from wiimocapd.errors import WiimocapError
from wiimocapd.skeleton import quat
from wiimocapd.skeleton.skeleton import Skeleton

__all__ = [
    "CANONICAL",
    "BONE_DIRECTIONS",
    "BODY_OFFSETS_M",
    "STANCES",
    "HINGES",
    "stance_for",
    "CanonicalError",
    "rest_offsets",
    "ensure_rest_offsets",
    "to_canonical",
    "conversion_matrices",
    "from_canonical",
    "canonical_skeleton",
    "canonical_body",
    "with_rest_offsets",
]

CANONICAL = "canonical"
"""``Skeleton.name`` of skeletons whose rotations are canonical (rest offsets identity)."""


class CanonicalError(WiimocapError, ValueError):
    """A skeleton that cannot be mapped onto the canonical humanoid."""


_X, _Y, _Z = (1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)
_MX, _MY = (-1.0, 0.0, 0.0), (0.0, -1.0, 0.0)

BONE_DIRECTIONS: Mapping[str, tuple[float, float, float]] = {
    "Hips": _Y, "Spine": _Y, "Chest": _Y, "Neck": _Y, "Head": _Y,
    "Shoulder_L": _X, "UpperArm_L": _X, "LowerArm_L": _X, "Hand_L": _X,
    "Shoulder_R": _MX, "UpperArm_R": _MX, "LowerArm_R": _MX, "Hand_R": _MX,
    "UpperLeg_L": _MY, "LowerLeg_L": _MY, "Foot_L": _Z,
    "UpperLeg_R": _MY, "LowerLeg_R": _MY, "Foot_R": _Z,
}
"""Canonical direction of each joint's bone (towards its main child or end site) in the
T-pose: the spine up, arms out to the sides, legs down, feet forward."""

_MAIN_CHILD = {"Hips": "Spine", "Chest": "Neck"}

BODY_OFFSETS_M: Mapping[str, tuple[float, float, float]] = {
    "Hips": (0.0, 0.90, 0.0),
    "Spine": (0.0, 0.157, 0.0), "Chest": (0.0, 0.090, 0.0), "Neck": (0.0, 0.164, 0.0),
    "Head": (0.0, 0.065, 0.0),
    "Shoulder_L": (0.050, 0.130, 0.0), "UpperArm_L": (0.053, 0.0, 0.0),
    "LowerArm_L": (0.243, 0.0, 0.0), "Hand_L": (0.223, 0.0, 0.0),
    "Shoulder_R": (-0.050, 0.130, 0.0), "UpperArm_R": (-0.053, 0.0, 0.0),
    "LowerArm_R": (-0.243, 0.0, 0.0), "Hand_R": (-0.223, 0.0, 0.0),
    "UpperLeg_L": (0.065, -0.022, 0.0), "LowerLeg_L": (0.0, -0.391, 0.0),
    "Foot_L": (0.0, -0.410, 0.0),
    "UpperLeg_R": (-0.065, -0.022, 0.0), "LowerLeg_R": (0.0, -0.391, 0.0),
    "Foot_R": (0.0, -0.410, 0.0),
}
"""The canonical body in T-pose, metres: each joint's offset from its parent (the root's: its
rest height). Proportions of the shipped mocap's performer, made left-right symmetric."""

_BODY_ENDS_M: Mapping[str, tuple[float, float, float]] = {
    "Neck": (0.0, 0.065, 0.0),  # the head joint, for joint sets without Head
    "Head": (0.0, 0.16, 0.0),
    "Hand_L": (0.08, 0.0, 0.0), "Hand_R": (-0.08, 0.0, 0.0),
    "Foot_L": (0.0, 0.0, 0.12), "Foot_R": (0.0, 0.0, 0.12),
}

#: A neutral standing stance of the shipped (Bandai Namco) skeleton, local rotations
#: ``[w, x, y, z]`` per joint-set joint: frame 0 of ``dataset-1_bow_normal_001`` (standing
#: upright, arms hanging, palms to the thighs), rounded to 4 decimals. Its bind pose is not a
#: body pose (see the module docstring), so its rest offsets come from this stance.
_BANDAI_STANCE: dict[str, tuple[float, float, float, float]] = {
    "Hips": (0.7005, -0.0897, -0.0871, 0.7026),
    "Spine": (0.6938, 0.7193, 0.0360, -0.0052),
    "Chest": (0.9995, 0.0181, -0.0080, -0.0242),
    "Neck": (0.9992, 0.0393, -0.0040, -0.0014),
    "Shoulder_L": (0.4833, -0.4548, -0.5168, -0.5409),
    "UpperArm_L": (0.7874, -0.1918, 0.2198, -0.5430),
    "LowerArm_L": (0.9866, 0.0000, -0.1631, -0.0000),
    "Hand_L": (0.9175, 0.3863, 0.0319, 0.0891),
    "Shoulder_R": (0.5573, 0.5204, -0.4368, 0.4773),
    "UpperArm_R": (0.8209, -0.0653, 0.1605, -0.5441),
    "LowerArm_R": (0.9756, -0.0000, -0.2193, 0.0000),
    "Hand_R": (0.9491, 0.3008, 0.0523, 0.0780),
    "UpperLeg_L": (0.0045, 0.0119, -0.0337, 0.9994),
    "LowerLeg_L": (0.9998, -0.0000, 0.0219, 0.0000),
    "Foot_L": (0.8957, -0.0936, -0.4321, 0.0467),
    "UpperLeg_R": (0.1302, -0.9907, -0.0345, -0.0215),
    "LowerLeg_R": (0.9992, 0.0000, 0.0408, -0.0000),
    "Foot_R": (0.8283, -0.2778, -0.4622, 0.1518),
}

STANCES: dict[str, Mapping[str, tuple[float, float, float, float]]] = {"bandai": _BANDAI_STANCE}
"""Reference stances of conventions whose bind pose is not a body pose, by convention name."""


# -------------------------------------------------------------------------------------------------
# rest offsets


def _frame(up: NDArray[np.float64], left: NDArray[np.float64]) -> NDArray[np.float64]:
    """Rotation (quaternion) whose canonical Y is ``up`` and canonical X is ``left`` made
    perpendicular to it."""
    nu = float(np.linalg.norm(up))
    if not nu > 0:
        raise CanonicalError("a torso bone has no length")
    y = up / nu
    x = left - left.dot(y) * y
    nx = np.linalg.norm(x)
    if nx < 1e-9 * max(float(np.linalg.norm(left)), 1e-300):
        raise CanonicalError("the left-right line is parallel to the bone")
    x = x / nx
    z = np.cross(x, y)
    return quat.from_matrix(np.stack([x, y, z], axis=1))


def _swing(a: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.float64]:
    """The smallest rotation taking direction ``a`` to direction ``b``."""
    a = a / np.linalg.norm(a)
    b = b / np.linalg.norm(b)
    c = float(np.clip(a.dot(b), -1.0, 1.0))
    axis = np.cross(a, b)
    s = np.linalg.norm(axis)
    if s < 1e-12:
        if c > 0:
            return quat.identity(())
        raise CanonicalError("a bone points exactly against its canonical direction")
    return quat.from_axis_angle(axis / s, np.arctan2(s, c))


def _forward(skeleton: Skeleton, local: NDArray[np.float64]
             ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    n = skeleton.n_joints
    gp = np.zeros((n, 3))
    gr = np.empty((n, 4))
    gr[0] = local[0]
    for j in range(1, n):
        p = skeleton.parents[j]
        gr[j] = quat.multiply(gr[p], local[j])
        gp[j] = gp[p] + quat.rotate(gr[p], skeleton.offsets[j])
    return gp, gr


def _check_humanoid(skeleton: Skeleton) -> None:
    miss = [j for j in ("Hips", "Spine", "Chest", "Neck", "UpperLeg_L", "UpperLeg_R",
                        "Shoulder_L", "Shoulder_R") if j not in skeleton.names]
    unknown = [j for j in skeleton.names if j not in BONE_DIRECTIONS]
    if miss or unknown or skeleton.names[0] != "Hips":
        raise CanonicalError(
            f"not a humanoid joint-set skeleton (joints {', '.join(skeleton.names)}): "
            + (f"missing {', '.join(miss)}" if miss else f"unknown {', '.join(unknown)}"))


def _twist_to(C: NDArray[np.float64], bone: tuple[float, float, float], w: NDArray[np.float64],
              target: tuple[float, float, float]) -> NDArray[np.float64]:
    """``C`` twisted about its canonical ``bone`` axis so the world hinge axis ``w`` lies along
    ``±target`` (whichever needs the smaller twist)."""
    c = np.asarray(bone)
    h = quat.rotate(quat.conjugate(C), w)
    h = h - h.dot(c) * c
    if np.linalg.norm(h) < 1e-6:
        return C
    t = np.asarray(target)
    phi = np.arctan2(np.cross(h, t).dot(c), h.dot(t))
    if abs(phi) > np.pi / 2:
        phi = phi - np.pi if phi > 0 else phi + np.pi
    return quat.multiply(C, quat.from_axis_angle(c, -phi))


_HINGE_TARGETS = {"UpperArm": _Y, "LowerArm": _Y, "UpperLeg": (1.0, 0.0, 0.0),
                  "LowerLeg": (1.0, 0.0, 0.0)}
"""Canonical direction of the elbow and knee hinge axes in the T-pose (palms down, knees
forward: the elbow bends the forearm forward about Y, the knee the shin back about X)."""

#: Conventions whose elbows and knees are clean hinges about a known local axis (the axis
#: the ``LowerArm_*`` / ``LowerLeg_*`` rotations turn about), by convention name. The twist of
#: the upper and lower limb segments then follows from the hinge instead of the stance.
HINGES: dict[str, Mapping[str, tuple[float, float, float]]] = {
    "bandai": {"LowerArm_L": _Y, "LowerArm_R": _Y, "LowerLeg_L": _Y, "LowerLeg_R": _Y},
}


def rest_offsets(skeleton: Skeleton, stance: ArrayLike | None = None,
                 hinges: Mapping[str, tuple[float, float, float]] | None = None
                 ) -> NDArray[np.float64]:
    """Per-joint rest offsets ``A_j`` (n_joints, 4) of a humanoid joint-set skeleton.

    Parameters
    ----------
    skeleton : Skeleton
        Joint-set names (``JOINTS_18`` or ``JOINTS_19``), offsets in any unit.
    stance : array_like (n_joints, 4), optional
        Local rotations of the reference pose; default the skeleton's own rest rotations (its
        bind pose), which must then be a body pose (spine up from the pelvis, legs down).
    hinges : mapping, optional
        Joint name → local hinge axis of the elbows / knees (:data:`HINGES`): the upper and
        lower limb segments are twisted so the hinge is the canonical one.

    Raises
    ------
    CanonicalError
        Not a humanoid joint set, or the reference pose is not a body pose.
    """
    _check_humanoid(skeleton)
    names = list(skeleton.names)
    local = skeleton.rest_rotations if stance is None else quat.normalize(np.asarray(stance, float))
    if local.shape != (len(names), 4):
        raise CanonicalError(f"stance: expected shape ({len(names)}, 4), got {local.shape}")
    gp, gr = _forward(skeleton, local)
    scale = max(float(np.abs(gp).max()), 1e-300)
    ix = {n: i for i, n in enumerate(names)}
    kids = {j: skeleton.children(j) for j in range(len(names))}

    def bone(j: int) -> NDArray[np.float64] | None:
        n = names[j]
        k = ix[_MAIN_CHILD[n]] if n in _MAIN_CHILD else (kids[j][0] if kids[j] else None)
        if k is not None:
            d = gp[k] - gp[j]
            if np.linalg.norm(d) > 1e-9 * scale:
                return d
            return bone(k)  # a joint on top of its child (CMU's Spine1 / Neck): the next bone
        e = skeleton.end_sites[j]
        if e is None or np.linalg.norm(e) < 1e-9:
            return None
        return quat.rotate(gr[j], e)

    spine = bone(0)
    if spine is None:
        raise CanonicalError("the spine has no length")
    if "UpperArm_L" not in ix or "UpperArm_R" not in ix:
        raise CanonicalError("not a humanoid joint-set skeleton: no upper arms")
    legs = [gp[ix["UpperLeg_L"]] - gp[0], gp[ix["UpperLeg_R"]] - gp[0]]
    thighs = [gp[kids[ix[s]][0]] - gp[ix[s]] if kids[ix[s]] else np.zeros(3)
              for s in ("UpperLeg_L", "UpperLeg_R")]
    if any(not np.linalg.norm(t) > 0 for t in thighs):
        raise CanonicalError("a thigh has no length")
    if max(float(np.dot(t / np.linalg.norm(t), spine / np.linalg.norm(spine)))
           for t in thighs) > -0.5:
        raise CanonicalError("the reference pose is not a body pose (the legs do not point away "
                             "from the spine); give the convention a stance")
    C = np.empty((len(names), 4))
    C[0] = _frame(spine, legs[0] - legs[1])
    shoulders = gp[ix["Shoulder_L"]] - gp[ix["Shoulder_R"]]
    if np.linalg.norm(shoulders) < 1e-6 * scale:  # collar bones on one point (CMU): the arms
        shoulders = gp[ix["UpperArm_L"]] - gp[ix["UpperArm_R"]]
    for j in range(1, len(names)):
        p = skeleton.parents[j]
        b = bone(j)
        if names[j] == "Chest":
            if b is None:
                raise CanonicalError("the chest has no length")
            C[j] = _frame(b, shoulders)
        elif b is None:
            C[j] = C[p]
        else:
            v = quat.rotate(C[p], np.asarray(BONE_DIRECTIONS[names[j]]))
            C[j] = quat.multiply(_swing(v, b), C[p])
        seg = names[j].rsplit("_", 1)[0]
        if hinges and seg in _HINGE_TARGETS:
            k = next((i for i in [j, *kids[j]] if names[i] in hinges), None)
            if k is not None:
                w = quat.rotate(gr[k], np.asarray(hinges[names[k]], dtype=np.float64))
                C[j] = _twist_to(C[j], BONE_DIRECTIONS[names[j]], w, _HINGE_TARGETS[seg])
    return quat.normalize(quat.multiply(quat.conjugate(gr), C))


def stance_for(convention: str, skeleton: Skeleton) -> NDArray[np.float64] | None:
    """The recorded stance of a convention (in the skeleton's joint order), or None."""
    table = STANCES.get(convention)
    if not table:
        return None
    return np.array([table[n] for n in skeleton.names], dtype=np.float64)


def with_rest_offsets(skeleton: Skeleton, convention: str = "") -> Skeleton:
    """The skeleton with its rest offsets filled in: from its bind pose when that is a body
    pose, else from the convention's recorded stance (and hinges).

    Raises
    ------
    CanonicalError
        Not a humanoid joint set, or neither the bind pose nor a stance fits.
    """
    try:
        ro = rest_offsets(skeleton)
    except CanonicalError as err:
        stance = stance_for(convention or skeleton.name, skeleton)
        if stance is None:
            raise CanonicalError(f"{err} (convention {convention or skeleton.name or 'unknown'} "
                                 "records no stance)") from None
        ro = rest_offsets(skeleton, stance, HINGES.get(convention or skeleton.name))
    return Skeleton(skeleton.names, skeleton.parents, skeleton.offsets, skeleton.rest_rotations,
                    skeleton.end_sites, convention or skeleton.name, ro)


def ensure_rest_offsets(skeleton: Skeleton) -> Skeleton:
    """A skeleton that has rest offsets: as given, or computed for files written before they
    were stored (whose skeletons came from the shipped mocap when the bind pose is not a body
    pose: the only convention with a stance)."""
    if skeleton.rest_offsets is not None:
        return skeleton
    return with_rest_offsets(skeleton, skeleton.name or "bandai")


# -------------------------------------------------------------------------------------------------
# conversion


def _offsets_of(skeleton: Skeleton) -> NDArray[np.float64]:
    if skeleton.rest_offsets is None:
        raise CanonicalError(f"skeleton {skeleton.name or '(unnamed)'} has no rest offsets: it "
                             "is not mapped onto the canonical humanoid")
    return skeleton.rest_offsets


def _left(p: NDArray[np.float64]) -> NDArray[np.float64]:
    """(..., 4, 4) matrices with ``_left(p) @ q == p ⊗ q``."""
    w, x, y, z = np.moveaxis(p, -1, 0)
    return np.stack([np.stack([w, -x, -y, -z], -1), np.stack([x, w, -z, y], -1),
                     np.stack([y, z, w, -x], -1), np.stack([z, -y, x, w], -1)], -2)


def _right(p: NDArray[np.float64]) -> NDArray[np.float64]:
    """(..., 4, 4) matrices with ``_right(p) @ q == q ⊗ p``."""
    w, x, y, z = np.moveaxis(p, -1, 0)
    return np.stack([np.stack([w, -x, -y, -z], -1), np.stack([x, w, z, -y], -1),
                     np.stack([y, -z, w, x], -1), np.stack([z, y, -x, w], -1)], -2)


def conversion_matrices(skeleton: Skeleton, inverse: bool = False) -> NDArray[np.float64]:
    """Per joint the 4x4 matrix of the (linear) map ``q ↦ A_p* ⊗ q ⊗ A_j`` (own → canonical;
    ``inverse``: canonical → own), shape (n_joints, 4, 4): one ``einsum`` per frame on the
    live path."""
    A = _offsets_of(skeleton)
    Ap = np.concatenate([quat.identity(1), A[list(skeleton.parents[1:])]])
    if inverse:
        return np.asarray(_left(Ap) @ _right(quat.conjugate(A)))
    return np.asarray(_left(quat.conjugate(Ap)) @ _right(A))


def _convert(local_rotations: ArrayLike, skeleton: Skeleton, inverse: bool) -> NDArray[np.float64]:
    q = np.asarray(local_rotations, dtype=np.float64)
    if q.shape[-2:] != (skeleton.n_joints, 4):
        raise ValueError(f"local_rotations: expected shape (..., {skeleton.n_joints}, 4), "
                         f"got {q.shape}")
    if skeleton.is_canonical:
        return q.copy()
    return np.einsum("jab,...jb->...ja", conversion_matrices(skeleton, inverse), q)


def to_canonical(local_rotations: ArrayLike, skeleton: Skeleton) -> NDArray[np.float64]:
    """Local rotations (..., n_joints, 4) on ``skeleton`` → canonical local rotations."""
    return _convert(local_rotations, skeleton, False)


def from_canonical(local_rotations: ArrayLike, skeleton: Skeleton) -> NDArray[np.float64]:
    """Canonical local rotations (..., n_joints, 4) → local rotations on ``skeleton``."""
    return _convert(local_rotations, skeleton, True)


def canonical_skeleton(skeleton: Skeleton) -> Skeleton:
    """The same body in the canonical frames: offsets and end sites re-expressed so that the
    rest (every rotation identity) is the T-pose and FK of converted rotations gives the same
    joint positions as the source (the root's offset, its rest position, is put above the
    origin; a leaf without a bone beyond it gets the canonical body's, to scale)."""
    A = _offsets_of(skeleton)
    offs = skeleton.offsets.copy()
    offs[0] = [0.0, float(offs[0, 1]), 0.0]  # at rest: standing above the origin
    for j in range(1, skeleton.n_joints):
        offs[j] = quat.rotate(quat.conjugate(A[skeleton.parents[j]]), skeleton.offsets[j])
    ends: list[NDArray[np.float64] | None] = []
    has_kids = {p for p in skeleton.parents if p >= 0}
    for j, e in enumerate(skeleton.end_sites):
        name = skeleton.names[j]
        if j not in has_kids and (e is None or np.linalg.norm(e) < 1e-9) and name in _BODY_ENDS_M:
            # no bone beyond the joint (Bandai's hands): the canonical body's, to scale
            body = np.linalg.norm(BODY_OFFSETS_M[name])
            ends.append(np.asarray(_BODY_ENDS_M[name]) * np.linalg.norm(offs[j]) / body)
        else:
            ends.append(None if e is None else quat.rotate(quat.conjugate(A[j]), e))
    return Skeleton(skeleton.names, skeleton.parents, offs, quat.identity(skeleton.n_joints),
                    tuple(ends), CANONICAL, quat.identity(skeleton.n_joints))


def canonical_body(names: tuple[str, ...], parents: tuple[int, ...],
                   lengths: ArrayLike | None = None) -> Skeleton:
    """The canonical T-pose body for a joint set, metres.

    Parameters
    ----------
    names, parents
        The joint set (``JOINTS_18`` or ``JOINTS_19`` order and tree).
    lengths : array_like (n_joints,), optional
        Length of each joint's offset (e.g. the ground truth's ``Skeleton.bone_lengths()``):
        the body's directions with these proportions. Default :data:`BODY_OFFSETS_M`.
    """
    if any(n not in BODY_OFFSETS_M for n in names):
        raise CanonicalError(f"no canonical body for joints {', '.join(names)}")
    offs = np.array([BODY_OFFSETS_M[n] for n in names], dtype=np.float64)
    if lengths is not None:
        ln = np.asarray(lengths, dtype=np.float64)
        if ln.shape != (len(names),) or not np.isfinite(ln).all():
            raise CanonicalError(f"lengths: expected {len(names)} finite values")
        offs = offs / np.linalg.norm(offs, axis=1, keepdims=True) * ln[:, None]
    has_kids = {p for p in parents if p >= 0}
    ends: list[NDArray[np.float64] | None] = []
    for i, n in enumerate(names):
        e = _BODY_ENDS_M.get(n)
        ends.append(None if i in has_kids or e is None else np.asarray(e, dtype=np.float64))
    return Skeleton(tuple(names), tuple(parents), offs, quat.identity(len(names)), tuple(ends),
                    CANONICAL, quat.identity(len(names)))
