"""Unit quaternions as numpy arrays ``[..., 4]``, ``[w, x, y, z]`` order (Hamilton, active).

Conventions (the whole project relies on them):

* ``[w, x, y, z]`` component order at every API; scipy's ``Rotation`` (``[x, y, z, w]``) inside.
* Hamilton product, active rotations: ``rotate(q, v) = q v q*`` and ``to_matrix(q) @ v`` agree,
  ``multiply(a, b)`` applies ``b`` first, then ``a`` (like ``A @ B`` on column vectors).
* Euler angles: ``from_euler(angles, "ZXY")`` (intrinsic, the BVH semantics) is
  ``R = Rz(angles[..., 0]) @ Rx(angles[..., 1]) @ Ry(angles[..., 2])``; ``intrinsic=False``
  reverses the product (extrinsic, fixed axes). Angles are radians unless ``degrees=True``.
* ``q`` and ``-q`` are the same rotation; functions that compare or blend rotations take care of the
  sign (``geodesic_angle``, ``slerp``, ``mean_quaternion``); before averaging, PCA or regression on
  quaternion coordinates, align them to a per-joint reference (``align_hemisphere``, not w>=0).

All functions are vectorised over the leading axes and broadcast like numpy.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial.transform import Rotation

__all__ = [
    "identity",
    "multiply",
    "conjugate",
    "inverse",
    "normalize",
    "from_matrix",
    "to_matrix",
    "from_euler",
    "to_euler",
    "from_axis_angle",
    "to_axis_angle",
    "rotate",
    "slerp",
    "log",
    "exp",
    "geodesic_angle",
    "align_hemisphere",
    "make_continuous",
    "mean_quaternion",
    "swing_twist",
    "heading",
    "remove_heading",
    "heading_free",
]

_EPS = 1e-12
_AXES = "XYZ"


def _as_float(q: ArrayLike) -> NDArray[np.float64]:
    return np.asarray(q, dtype=np.float64)


def _check4(q: NDArray[np.float64], name: str = "q") -> None:
    if q.shape[-1:] != (4,):
        raise ValueError(f"{name} must have shape (..., 4), got {q.shape}")


def _to_scipy(q: NDArray[np.float64]) -> tuple[Rotation, tuple[int, ...]]:
    """Flat scipy Rotation from ``[..., 4]`` wxyz (the reshape keeps scipy < 1.15 working)."""
    lead = q.shape[:-1]
    flat = q.reshape(-1, 4)
    return Rotation.from_quat(flat[:, [1, 2, 3, 0]]), lead


def _from_scipy(r: Rotation, lead: tuple[int, ...]) -> NDArray[np.float64]:
    xyzw = np.asarray(r.as_quat()).reshape(-1, 4)
    return np.ascontiguousarray(xyzw[:, [3, 0, 1, 2]]).reshape(*lead, 4)


def identity(shape: int | Sequence[int] = ()) -> NDArray[np.float64]:
    """Identity rotations, the neutral element and the default rest rotation.

    Parameters
    ----------
    shape : int or sequence of int
        Leading shape.

    Returns
    -------
    ndarray, shape (*shape, 4)
    """
    lead = (shape,) if isinstance(shape, int) else tuple(shape)
    q = np.zeros((*lead, 4))
    q[..., 0] = 1.0
    return q


def multiply(a: ArrayLike, b: ArrayLike) -> NDArray[np.float64]:
    """Hamilton product ``a ⊗ b``: the rotation ``b`` followed by ``a`` (``A @ B``).

    Parameters
    ----------
    a, b : array_like, shape (..., 4)
        Quaternions ``[w, x, y, z]``, broadcast against each other.

    Returns
    -------
    ndarray, shape (..., 4)
    """
    a, b = _as_float(a), _as_float(b)
    _check4(a, "a")
    _check4(b, "b")
    aw, ax, ay, az = np.moveaxis(a, -1, 0)
    bw, bx, by, bz = np.moveaxis(b, -1, 0)
    return np.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        axis=-1,
    )


def conjugate(q: ArrayLike) -> NDArray[np.float64]:
    """Conjugate ``[w, -x, -y, -z]``: the inverse rotation of a unit quaternion.

    Parameters
    ----------
    q : array_like, shape (..., 4)

    Returns
    -------
    ndarray, shape (..., 4)
    """
    q = _as_float(q)
    _check4(q)
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def inverse(q: ArrayLike) -> NDArray[np.float64]:
    """Multiplicative inverse ``q* / |q|²``, for quaternions that are not exactly unit.

    Parameters
    ----------
    q : array_like, shape (..., 4)

    Returns
    -------
    ndarray, shape (..., 4)
    """
    q = _as_float(q)
    return conjugate(q) / np.sum(q * q, axis=-1, keepdims=True)


def normalize(q: ArrayLike) -> NDArray[np.float64]:
    """Scale to unit norm so products and averages stay rotations; zero raises.

    Parameters
    ----------
    q : array_like, shape (..., 4)

    Returns
    -------
    ndarray, shape (..., 4)
    """
    q = _as_float(q)
    _check4(q)
    n = np.linalg.norm(q, axis=-1, keepdims=True)
    if np.any(n < _EPS):
        raise ValueError("cannot normalise a zero quaternion")
    return q / n


def from_matrix(m: ArrayLike) -> NDArray[np.float64]:
    """Quaternions of rotation matrices (scipy's robust Shepperd-style method).

    Parameters
    ----------
    m : array_like, shape (..., 3, 3)
        Rotation matrices acting on column vectors.

    Returns
    -------
    ndarray, shape (..., 4)
    """
    m = _as_float(m)
    if m.shape[-2:] != (3, 3):
        raise ValueError(f"m must have shape (..., 3, 3), got {m.shape}")
    lead = m.shape[:-2]
    return _from_scipy(Rotation.from_matrix(m.reshape(-1, 3, 3)), lead)


def to_matrix(q: ArrayLike) -> NDArray[np.float64]:
    """Rotation matrices ``R`` with ``R @ v == rotate(q, v)``; ``q`` need not be unit.

    Parameters
    ----------
    q : array_like, shape (..., 4)

    Returns
    -------
    ndarray, shape (..., 3, 3)
    """
    q = normalize(q)
    w, x, y, z = np.moveaxis(q, -1, 0)
    m = np.stack(
        [
            1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
            2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
            2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y),
        ],
        axis=-1,
    )
    return m.reshape(*q.shape[:-1], 3, 3)


def _check_order(order: str) -> str:
    order = order.upper()
    if len(order) != 3 or any(c not in _AXES for c in order) or order[1] in order[::2]:
        raise ValueError(f"Euler order must be 3 of X/Y/Z, no axis twice in a row: {order!r}")
    return order


def from_euler(
    angles: ArrayLike, order: str, intrinsic: bool = True, degrees: bool = False
) -> NDArray[np.float64]:
    """Quaternions from Euler angles; intrinsic ``"ZXY"`` = BVH's ``Zrotation Xrotation Yrotation``.

    Parameters
    ----------
    angles : array_like, shape (..., 3)
        ``angles[..., i]`` is the angle about axis ``order[i]``.
    order : str
        Three axes, e.g. ``"ZXY"``, ``"XYZ"`` or a proper order such as ``"ZXZ"``.
    intrinsic : bool
        True: ``R = R0 @ R1 @ R2`` (rotating axes, BVH). False: ``R = R2 @ R1 @ R0`` (fixed axes).
    degrees : bool
        Angles in degrees instead of radians.

    Returns
    -------
    ndarray, shape (..., 4)
    """
    order = _check_order(order)
    a = _as_float(angles)
    if a.shape[-1:] != (3,):
        raise ValueError(f"angles must have shape (..., 3), got {a.shape}")
    if degrees:
        a = np.deg2rad(a)
    q = None
    for i, axis in enumerate(order):
        qi = _axis_quat(_AXES.index(axis), a[..., i])
        q = qi if q is None else (multiply(q, qi) if intrinsic else multiply(qi, q))
    assert q is not None
    return q


def _axis_quat(axis: int, angle: NDArray[np.float64]) -> NDArray[np.float64]:
    q = np.zeros((*np.shape(angle), 4))
    q[..., 0] = np.cos(angle / 2)
    q[..., 1 + axis] = np.sin(angle / 2)
    return q


def to_euler(
    q: ArrayLike, order: str, intrinsic: bool = True, degrees: bool = False
) -> NDArray[np.float64]:
    """Euler angles inverting ``from_euler`` (scipy's algorithm; gimbal lock sets the third to 0).

    Parameters
    ----------
    q : array_like, shape (..., 4)
    order, intrinsic, degrees
        As in ``from_euler``.

    Returns
    -------
    ndarray, shape (..., 3)
        Tait-Bryan orders: first and third angle in (-π, π], middle in [-π/2, π/2].
    """
    order = _check_order(order)
    r, lead = _to_scipy(normalize(q))
    seq = order if intrinsic else order.lower()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # gimbal lock: scipy warns and still answers
        e = r.as_euler(seq, degrees=degrees)
    return np.asarray(e).reshape(*lead, 3)


def from_axis_angle(axis: ArrayLike, angle: ArrayLike) -> NDArray[np.float64]:
    """Rotation by ``angle`` radians about ``axis`` (normalised here; right-hand rule).

    Parameters
    ----------
    axis : array_like, shape (..., 3)
    angle : array_like, shape (...)

    Returns
    -------
    ndarray, shape (..., 4)
    """
    axis = _as_float(axis)
    n = np.linalg.norm(axis, axis=-1, keepdims=True)
    if np.any(n < _EPS):
        raise ValueError("rotation axis must be non-zero")
    half = 0.5 * _as_float(angle)[..., None]
    vec = np.sin(half) * axis / n
    return np.concatenate([np.broadcast_to(np.cos(half), (*vec.shape[:-1], 1)), vec], axis=-1)


def to_axis_angle(q: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Unit axis and angle in [0, π] (axis ``[1, 0, 0]`` for the identity).

    Parameters
    ----------
    q : array_like, shape (..., 4)

    Returns
    -------
    axis : ndarray, shape (..., 3)
    angle : ndarray, shape (...)
    """
    v = log(q)
    angle = np.linalg.norm(v, axis=-1)
    safe = np.where(angle > _EPS, angle, 1.0)[..., None]
    axis = np.where(angle[..., None] > _EPS, v / safe, np.array([1.0, 0.0, 0.0]))
    return axis, angle


def rotate(q: ArrayLike, v: ArrayLike) -> NDArray[np.float64]:
    """Rotate vectors: ``q v q*`` for unit ``q`` (same as ``to_matrix(q) @ v``).

    Parameters
    ----------
    q : array_like, shape (..., 4)
    v : array_like, shape (..., 3)
        Broadcast against ``q``'s leading axes.

    Returns
    -------
    ndarray, shape (..., 3)
    """
    q, v = _as_float(q), _as_float(v)
    _check4(q)
    w = q[..., :1]
    u = q[..., 1:]
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


def slerp(q0: ArrayLike, q1: ArrayLike, t: ArrayLike) -> NDArray[np.float64]:
    """Constant-speed interpolation along the shorter arc (``q1`` is sign-aligned to ``q0``).

    Parameters
    ----------
    q0, q1 : array_like, shape (..., 4)
        Unit quaternions.
    t : array_like, shape (...)
        Fractions; 0 gives ``q0``, 1 gives ``±q1`` (the sign nearer ``q0``).

    Returns
    -------
    ndarray, shape (..., 4)
    """
    q0, q1 = _as_float(q0), _as_float(q1)
    t = _as_float(t)[..., None]
    d = np.sum(q0 * q1, axis=-1, keepdims=True)
    q1 = np.where(d < 0, -q1, q1)
    d = np.abs(d)
    theta = np.arccos(np.clip(d, -1.0, 1.0))
    s = np.sin(theta)
    small = s < 1e-9
    s_safe = np.where(small, 1.0, s)
    w0 = np.where(small, 1.0 - t, np.sin((1.0 - t) * theta) / s_safe)
    w1 = np.where(small, t, np.sin(t * theta) / s_safe)
    out = w0 * q0 + w1 * q1
    return out / np.linalg.norm(out, axis=-1, keepdims=True)


def log(q: ArrayLike) -> NDArray[np.float64]:
    """Rotation vector ``angle · axis`` (angle in [0, π]); twice the quaternion logarithm.

    Parameters
    ----------
    q : array_like, shape (..., 4)
        ``q`` and ``-q`` give the same vector.

    Returns
    -------
    ndarray, shape (..., 3)
    """
    q = normalize(q)
    q = np.where(q[..., :1] < 0, -q, q)
    v = q[..., 1:]
    s = np.linalg.norm(v, axis=-1, keepdims=True)
    angle = 2.0 * np.arctan2(s, q[..., :1])
    # angle / s -> 2 as s -> 0 (series 2 + s²/3 keeps precision near the identity)
    scale = np.where(s > 1e-6, angle / np.where(s > 1e-6, s, 1.0), 2.0 + s * s / 3.0)
    return scale * v


def exp(rotvec: ArrayLike) -> NDArray[np.float64]:
    """Unit quaternion of a rotation vector (inverse of ``log``).

    Parameters
    ----------
    rotvec : array_like, shape (..., 3)
        ``angle · axis`` in radians.

    Returns
    -------
    ndarray, shape (..., 4)
    """
    r = _as_float(rotvec)
    if r.shape[-1:] != (3,):
        raise ValueError(f"rotvec must have shape (..., 3), got {r.shape}")
    angle = np.linalg.norm(r, axis=-1, keepdims=True)
    half = 0.5 * angle
    # sin(angle/2)/angle -> 1/2 - angle²/48 near 0
    big = angle > 1e-6
    k = np.where(big, np.sin(half) / np.where(big, angle, 1.0), 0.5 - angle * angle / 48.0)
    return np.concatenate([np.cos(half), k * r], axis=-1)


def geodesic_angle(q1: ArrayLike, q2: ArrayLike) -> NDArray[np.float64]:
    """Angle of the relative rotation, ``2·acos(min(1, |⟨q1, q2⟩|))`` radians (sign-blind metric).

    Parameters
    ----------
    q1, q2 : array_like, shape (..., 4)
        Unit quaternions.

    Returns
    -------
    ndarray, shape (...)
        In [0, π].
    """
    q1, q2 = _as_float(q1), _as_float(q2)
    rel = multiply(conjugate(q1), q2)
    # 2·atan2(|v|, |w|) equals 2·acos(min(1, |w|)) for unit inputs but keeps full precision near 0
    return 2.0 * np.arctan2(np.linalg.norm(rel[..., 1:], axis=-1), np.abs(rel[..., 0]))


def align_hemisphere(q: ArrayLike, reference: ArrayLike) -> NDArray[np.float64]:
    """Flip signs so ``⟨q, reference⟩ >= 0``: one hemisphere per joint before averaging/PCA.

    Use a per-joint rest or mean rotation as reference, not the identity (``w >= 0`` flips joints
    that sit near 180°, e.g. thighs in the shared skeleton).

    Parameters
    ----------
    q : array_like, shape (..., 4)
    reference : array_like, shape (..., 4)
        Broadcast against ``q`` (e.g. shape (n_joints, 4) for q of shape (n_frames, n_joints, 4)).

    Returns
    -------
    ndarray, shape of ``q``
    """
    q, ref = _as_float(q), _as_float(reference)
    _check4(q)
    _check4(ref, "reference")
    d = np.sum(q * ref, axis=-1, keepdims=True)
    return np.where(d < 0, -q, q)


def make_continuous(q_seq: ArrayLike, axis: int = 0) -> NDArray[np.float64]:
    """Flip each sample's sign to match the previous one, so sequences have no ±q jumps.

    Parameters
    ----------
    q_seq : array_like, shape (n, ..., 4)
        Sequence along ``axis`` (default the first).
    axis : int
        Time axis (not the last one).

    Returns
    -------
    ndarray, same shape
        The first sample keeps its sign.
    """
    q = np.moveaxis(_as_float(q_seq), axis, 0)
    _check4(q, "q_seq")
    if q.shape[0] < 2:
        return np.moveaxis(q.copy(), 0, axis)
    flip = np.sum(q[1:] * q[:-1], axis=-1) < 0
    parity = np.cumsum(flip, axis=0) % 2 == 1
    sign = np.concatenate([np.ones((1, *flip.shape[1:])), np.where(parity, -1.0, 1.0)])
    return np.moveaxis(q * sign[..., None], 0, axis)


def mean_quaternion(
    q: ArrayLike, weights: ArrayLike | None = None, axis: int = 0
) -> NDArray[np.float64]:
    """Weighted average rotation (Markley's eigenvector method: sign-blind, exact for ±q).

    Parameters
    ----------
    q : array_like, shape (n, ..., 4)
        Samples along ``axis``.
    weights : array_like, shape (n,) or broadcastable to q's shape without the last axis, optional
        Non-negative weights; uniform if omitted.
    axis : int
        Sample axis.

    Returns
    -------
    ndarray, shape (..., 4)
        The principal eigenvector of ``Σ w q qᵀ``, signed to agree with the majority of samples
        (``⟨mean, Σ w·q⟩ >= 0``) so results are reproducible.
    """
    q = np.moveaxis(_as_float(q), axis, 0)
    _check4(q)
    if q.shape[0] == 0:
        raise ValueError("mean of zero quaternions")
    if weights is None:
        w = np.ones(q.shape[:-1])
    else:
        w = np.asarray(weights, dtype=np.float64)
        if w.ndim == 1:
            w = w.reshape(-1, *([1] * (q.ndim - 2)))
        w = np.broadcast_to(w, q.shape[:-1])
    if np.any(w < 0):
        raise ValueError("weights must be non-negative")
    m = np.einsum("n...,n...i,n...j->...ij", w, q, q)
    _, vecs = np.linalg.eigh(m)
    mean = vecs[..., :, -1]
    ref = np.einsum("n...,n...i->...i", w, q)
    mean = np.where(np.sum(mean * ref, axis=-1, keepdims=True) < 0, -mean, mean)
    return normalize(mean)


def swing_twist(
    q: ArrayLike, axis: ArrayLike = (0.0, 1.0, 0.0)
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Split ``q = swing ⊗ twist``: twist about ``axis``, swing about an axis perpendicular to it.

    The twist is the same whether it is applied first (``q = swing ⊗ twist``) or last
    (``q = twist ⊗ swing'``); only the swing differs. See ``remove_heading`` for the second form.

    Parameters
    ----------
    q : array_like, shape (..., 4)
    axis : array_like, shape (3,) or (..., 3)

    Returns
    -------
    swing, twist : ndarray, shape (..., 4)
        If the twist is undefined (180° swing), twist is the identity.
    """
    q = normalize(q)
    a = _as_float(axis)
    a = a / np.linalg.norm(a, axis=-1, keepdims=True)
    p = np.sum(q[..., 1:] * a, axis=-1, keepdims=True)
    vec = p * a
    twist = np.concatenate([np.broadcast_to(q[..., :1], (*vec.shape[:-1], 1)), vec], axis=-1)
    n = np.linalg.norm(twist, axis=-1, keepdims=True)
    twist = np.where(n > 1e-9, twist / np.where(n > 1e-9, n, 1.0), identity(()))
    swing = multiply(q, conjugate(twist))
    return swing, twist


def heading(q_root: ArrayLike, up: ArrayLike = (0.0, 1.0, 0.0)) -> NDArray[np.float64]:
    """The heading (rotation about world ``up``) in ``q_root = heading ⊗ tilt``.

    Parameters
    ----------
    q_root : array_like, shape (..., 4)
        Global root orientation.
    up : array_like, shape (3,)
        World vertical (Y for our BVH files).

    Returns
    -------
    ndarray, shape (..., 4)
    """
    return swing_twist(q_root, up)[1]


def remove_heading(q_root: ArrayLike, up: ArrayLike = (0.0, 1.0, 0.0)) -> NDArray[np.float64]:
    """Tilt-only root rotation ``heading* ⊗ q_root``: what gravity-sensing accelerometers can see.

    ``q_root = heading(q_root) ⊗ remove_heading(q_root)`` and the result has no component about
    ``up`` (its vector part is perpendicular to ``up``), so ``R_tilt.T @ g == R_root.T @ g``.

    Parameters
    ----------
    q_root : array_like, shape (..., 4)
        Global root orientation.
    up : array_like, shape (3,)

    Returns
    -------
    ndarray, shape (..., 4)
    """
    q_root = normalize(q_root)
    return multiply(conjugate(heading(q_root, up)), q_root)


heading_free = remove_heading
