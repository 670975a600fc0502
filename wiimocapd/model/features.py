"""Pose targets and sensor features shared by every pose model (pure numpy, no I/O).

**Pose target.** 18 local joint rotations ``[w, x, y, z]``; the root's is its global orientation.
Accelerometers sense gravity, not heading about the vertical, so the root is reduced to its tilt
(``quat.remove_heading``, world up = +Y) before anything is learned, and scored without heading.
Each joint is hemisphere-aligned to a per-joint *reference rotation* (the Markley mean of the
training targets, ``quat.mean_quaternion``) before averaging, PCA or regression: ``w >= 0`` would
flip joints that sit near 180° (the thighs of the shared skeleton) back and forth. Outputs are
renormalised per joint and re-aligned to the reference.

**Sensor features.** Each of the ``3 * n_used`` accelerometer columns (g) is standardised by the
training mean and standard deviation (floored at 0.05 g so a near-constant axis cannot blow up).
A sensor that is not available is replaced by 0 after standardisation, i.e. by its training mean.
Windowed models see the standardised frame at a few past lags (``lags`` in frames, 0 first);
before the first frame of a sequence the first frame is repeated (batch and stream alike).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from wiimocapd.skeleton import quat

__all__ = [
    "UP",
    "STD_FLOOR_G",
    "tilt_only",
    "strip_heading_y",
    "reference_rotations",
    "encode_poses",
    "decode_poses",
    "fit_scaler",
    "standardise",
    "window_index",
    "lag_weights",
    "windows",
]

#: World vertical of the joint-set skeletons (BVH Y up).
UP = (0.0, 1.0, 0.0)
#: Smallest standard deviation used when standardising a sensor column (g).
STD_FLOOR_G = 0.05


def tilt_only(local_rotations: NDArray[np.floating]) -> NDArray[np.float64]:
    """Return a float64 copy with the root (joint 0) reduced to its tilt (heading removed)."""
    q = np.array(local_rotations, dtype=np.float64)
    q[:, 0] = quat.remove_heading(q[:, 0], UP)
    return quat.normalize(q)


def reference_rotations(local_rotations: NDArray[np.float64]) -> NDArray[np.float64]:
    """Per-joint Markley mean rotation over frames, shape (n_joints, 4)."""
    return quat.mean_quaternion(np.asarray(local_rotations, dtype=np.float64), axis=0)


def encode_poses(local_rotations: NDArray[np.float64],
                 reference: NDArray[np.float64]) -> NDArray[np.float64]:
    """(n, J, 4) rotations -> (n, 4J) vectors aligned to the per-joint reference."""
    q = np.asarray(local_rotations, dtype=np.float64)
    return quat.align_hemisphere(q, reference).reshape(q.shape[0], -1)


def decode_poses(
    vectors: NDArray[np.float64], reference: NDArray[np.float64]
) -> NDArray[np.float64]:
    """(n, 4J) vectors -> (n, J, 4) unit quaternions in the reference's hemisphere.

    A joint whose vector is (numerically) zero falls back to its reference rotation. The root
    (joint 0) is made exactly tilt-only (no rotation about world up), whatever the regressor
    produced, so the wire format's ``root_tilt_only`` holds.
    """
    if len(vectors) == 1:
        return _decode_pose(np.asarray(vectors[0], dtype=np.float64), reference)[None]
    v = np.asarray(vectors, dtype=np.float64).reshape(len(vectors), -1, 4)
    n = np.sqrt(np.einsum("nji,nji->nj", v, v))
    if (n > 1e-9).all():
        q = v / n[..., None]
    else:
        ok = (n > 1e-9)[..., None]
        q = np.where(ok, v / np.where(ok, n[..., None], 1.0), reference[None])
    q[:, 0] = strip_heading_y(q[:, 0])
    d = np.einsum("nji,ji->nj", q, reference)
    if (d < 0).any():
        q[d < 0] *= -1.0
    return q


_ONES4 = np.ones(4)


def _decode_pose(vector: NDArray[np.float64], reference: NDArray[np.float64]
                 ) -> NDArray[np.float64]:
    """:func:`decode_poses` for one frame, the live path: the same operations in ~10 numpy
    calls (row sums as products with a ones vector)."""
    q = vector.reshape(-1, 4)
    n = np.sqrt(np.square(q) @ _ONES4)
    if np.minimum.reduce(n) > 1e-9:  # the ufunc itself: ndarray.min() adds a Python layer
        q = q / n[:, None]
    else:
        ok = (n > 1e-9)[:, None]
        q = np.where(ok, q / np.where(ok, n[:, None], 1.0), reference)
    q[0] = _strip_heading_y_row(*q[0].tolist())
    d = (q * reference) @ _ONES4
    if np.minimum.reduce(d) < 0:
        q[d < 0] *= -1.0
    return q


def _strip_heading_y_row(w: float, x: float, y: float, z: float
                         ) -> tuple[float, float, float, float]:
    """:func:`strip_heading_y` of one quaternion, in Python floats."""
    n = math.sqrt(w * w + y * y)
    aw, ay = (w / n, -y / n) if n > 1e-12 else (1.0, 0.0)
    return (aw * w - ay * y, aw * x + ay * z, 0.0, aw * z - ay * x)


def strip_heading_y(q: NDArray[np.float64]) -> NDArray[np.float64]:
    """``remove_heading`` for world up = +Y, inlined for the per-frame path: with the twist
    h = (w, 0, y, 0)/|.|, return h* ⊗ q, whose y component is exactly 0. One frame is done in
    Python floats (same IEEE operations as the vectorised path, so identical results)."""
    if len(q) == 1:
        return np.array([_strip_heading_y_row(*q[0].tolist())])
    w, x, y, z = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    norm = np.sqrt(w * w + y * y)
    ok = norm > 1e-12
    aw = np.where(ok, w / np.where(ok, norm, 1.0), 1.0)
    ay = np.where(ok, -y / np.where(ok, norm, 1.0), 0.0)
    return np.stack([aw * w - ay * y, aw * x + ay * z, np.zeros_like(w), aw * z - ay * x], axis=1)


def fit_scaler(X: NDArray[np.floating]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Column mean and floored standard deviation of the training sensor matrix."""
    Xa = np.asarray(X, dtype=np.float64)
    return Xa.mean(axis=0), np.maximum(Xa.std(axis=0), STD_FLOOR_G)


def standardise(X: NDArray[np.floating], mean: NDArray[np.float64], std: NDArray[np.float64],
                col_available: NDArray[np.bool_] | None = None) -> NDArray[np.float64]:
    """(X - mean) / std, with unavailable columns set to 0 (the training mean)."""
    Z = (np.asarray(X, dtype=np.float64) - mean) / std
    if col_available is not None:
        Z = np.where(col_available, Z, 0.0)
    return Z


def window_index(n: int, lags: tuple[int, ...],
                 starts: NDArray[np.int64] | None = None) -> NDArray[np.int64]:
    """Row indices (n, len(lags)) of frame t - lag, clamped at the start of each sequence.

    ``starts[i]`` is the first row of row i's sequence (clip); default 0 for all rows.
    """
    t = np.arange(n)[:, None] - np.asarray(lags, dtype=np.int64)[None, :]
    s = np.zeros(n, dtype=np.int64) if starts is None else np.asarray(starts, dtype=np.int64)
    return np.maximum(t, s[:, None])


def lag_weights(lags: tuple[int, ...], pool: str) -> NDArray[np.float64] | None:
    """How each window entry combines the past frames: (len(lags), max(lags) + 1) weights over
    lags 0 … max, or None for ``pool="point"`` (entry i is frame t - lags[i]).

    ``pool="mean"``: entry i is the mean of the frames after the previous lag up to lags[i]
    (lags 0, 3, 6 → frame t, mean of t-1 … t-3, mean of t-4 … t-6): the window then uses every
    frame of its span, not one in a few, so noise averages out and fast motion does not alias.
    """
    if pool == "point":
        return None
    if pool != "mean":
        raise ValueError(f"lag_pool: expected 'point' or 'mean', got {pool!r}")
    lg = [int(v) for v in lags]
    if not lg or lg[0] != 0 or any(b <= a for a, b in zip(lg, lg[1:])):
        raise ValueError(f"lag_pool 'mean' needs increasing lags starting at 0, got {lg}")
    A = np.zeros((len(lg), lg[-1] + 1))
    A[0, 0] = 1.0
    for i in range(1, len(lg)):
        A[i, lg[i - 1] + 1:lg[i] + 1] = 1.0 / (lg[i] - lg[i - 1])
    return A


def windows(Z: NDArray[np.float64], lags: tuple[int, ...], starts: NDArray[np.int64] | None = None,
            pool: str = "point", chunk: int = 4096,
            rows: NDArray[np.integer] | None = None) -> NDArray[np.float64]:
    """Windows (n, len(lags), d) of the frames Z (n, d): per :func:`lag_weights`, frames before
    a sequence's start (``starts``, see :func:`window_index`) being its first frame.

    ``rows`` gives the windows ending at those frames only (in that order), so a subsample of
    a large database never needs the windows of every frame in memory."""
    A = lag_weights(lags, pool)
    if rows is None and A is None:
        return Z[window_index(len(Z), lags, starts)]
    st = np.zeros(len(Z), dtype=np.int64) if starts is None else np.asarray(starts, np.int64)
    r = np.arange(len(Z), dtype=np.int64) if rows is None else np.asarray(rows, np.int64)
    span = tuple(range(A.shape[1])) if A is not None else tuple(int(v) for v in lags)
    out = np.empty((len(r), len(lags), Z.shape[1]))
    for a in range(0, len(r), chunk):  # (chunk, max lag + 1, d) at a time, not the whole span
        end = r[a:a + chunk]
        # frame end - lag, clamped to its sequence's first frame
        idx = np.maximum(end[:, None] - np.asarray(span, np.int64)[None, :], st[end][:, None])
        out[a:a + chunk] = Z[idx] if A is None else np.matmul(A, Z[idx])
    return out


def sequence_starts(clip: NDArray[np.integer]) -> NDArray[np.int64]:
    """First row of each row's run of equal clip ids (rows of one clip are contiguous)."""
    c = np.asarray(clip)
    n = len(c)
    new = np.ones(n, dtype=bool)
    new[1:] = c[1:] != c[:-1]
    first = np.nonzero(new)[0]
    return first[np.cumsum(new) - 1].astype(np.int64)
