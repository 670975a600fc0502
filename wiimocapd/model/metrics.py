"""Accuracy, smoothness and lag of estimated poses against ground truth (pure numpy).

Conventions (all documented in the eval output):

- ``angle_err_deg``: mean over frames and all 18 joints of the geodesic angle
  ``2 atan2(|v|, |w|)`` of ``q_gt* q_est`` between *local* rotations, degrees. The root is
  compared without heading (both reduced with ``quat.remove_heading``): accelerometers cannot
  see heading and the model estimates the tilt only.
- ``rms_eq4_rad``: the paper's Eq. 4, ``e_k = sqrt(mean_i (q~_ki - q_ki)^2)`` over the 54 Euler
  joint angles of frame k (intrinsic ``ZXY``, the shared BVH files' channel order, radians; root
  without heading), averaged over frames. Each angle difference is wrapped to (-pi, pi] so a
  +179/-179 degree pair counts as 2 degrees, not 358. Euler angles are not a metric (near
  gimbal lock two close rotations can have distant angles), which is why ``angle_err_deg`` is
  the headline number.
- ``pos_err_cm``: mean Euclidean error of the 18 joint positions by forward kinematics of the
  joint-set skeleton, root at the origin for both (root-aligned), the estimate's root rotation
  = the ground truth's heading composed with the estimated tilt (heading taken from ground truth).
- ``jitter_ratio``: mean jerk magnitude (third difference x rate^3) of those root-aligned joint
  positions, estimate / ground truth (1 = as smooth as the mocap).
- ``lag_ms``: how far the estimate trails the motion, ms (positive = late): the delay at the
  peak nearest zero (of those at least half the highest) of the normalised cross-correlation
  (Pearson, the same mocap frames at every delay) of all joints' mean-removed rotation-vector
  trajectories (``log(ref* q)`` per joint, 54 signals), searched over +-0.5 s and refined below
  a frame by a parabola through the peak; NaN for an estimate that hardly moves. Both
  trajectories are on the capture clock: the pose of the frame at tick t against the mocap
  at t (see docs/model.md, "lag_ms").
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from wiimocapd.model.features import UP
from wiimocapd.skeleton import quat
from wiimocapd.skeleton.kinematics import Skeleton, forward_kinematics

__all__ = ["METRIC_KEYS", "angle_errors_deg", "rms_eq4_rad", "position_error_cm",
           "jitter_ratio", "lag_ms", "clip_metrics", "summarise"]

METRIC_KEYS = ("frames", "angle_err_deg", "rms_eq4_rad", "pos_err_cm", "jitter_ratio",
               "lag_ms", "predict_ms_p50", "predict_ms_p99")
EULER_ORDER = "ZXY"


def _tilt(q: NDArray[np.float64]) -> NDArray[np.float64]:
    out = np.array(q, dtype=np.float64)
    out[:, 0] = quat.remove_heading(out[:, 0], UP)
    return out


def angle_errors_deg(est: NDArray[np.float64], gt: NDArray[np.float64]) -> NDArray[np.float64]:
    """Per frame and joint geodesic local angle error (n, J) in degrees, root without heading."""
    return np.degrees(quat.geodesic_angle(_tilt(gt), _tilt(est)))


def rms_eq4_rad(est: NDArray[np.float64], gt: NDArray[np.float64]) -> float:
    """Mean over frames of the paper's Eq. 4 RMS over Euler joint angles (radians)."""
    e = quat.to_euler(_tilt(est), EULER_ORDER)
    g = quat.to_euler(_tilt(gt), EULER_ORDER)
    d = np.angle(np.exp(1j * (e - g)))  # wrap to (-pi, pi]
    per_frame = np.sqrt(np.mean(d.reshape(len(d), -1) ** 2, axis=1))
    return float(per_frame.mean())


def _root_aligned_positions(skeleton: Skeleton, q: NDArray[np.float64]) -> NDArray[np.float64]:
    return forward_kinematics(skeleton, np.zeros((len(q), 3)), q)[0]


def _with_gt_heading(est: NDArray[np.float64], gt: NDArray[np.float64]) -> NDArray[np.float64]:
    out = np.array(est, dtype=np.float64)
    out[:, 0] = quat.multiply(quat.heading(gt[:, 0], UP), quat.remove_heading(est[:, 0], UP))
    return out


def position_error_cm(skeleton: Skeleton, est: NDArray[np.float64],
                      gt: NDArray[np.float64]) -> float:
    """Root-aligned mean joint position error (cm); heading from ground truth."""
    pe = _root_aligned_positions(skeleton, _with_gt_heading(est, gt))
    pg = _root_aligned_positions(skeleton, np.asarray(gt, dtype=np.float64))
    return float(100.0 * np.linalg.norm(pe - pg, axis=-1).mean())


def _jerk(p: NDArray[np.float64], rate_hz: float) -> float:
    if len(p) < 4:
        return 0.0
    j = (p[3:] - 3 * p[2:-1] + 3 * p[1:-2] - p[:-3]) * rate_hz**3
    return float(np.linalg.norm(j, axis=-1).mean())


def jitter_ratio(skeleton: Skeleton, est: NDArray[np.float64], gt: NDArray[np.float64],
                 rate_hz: float = 60.0) -> float:
    """Mean jerk of root-aligned joint positions, estimate / ground truth."""
    je = _jerk(_root_aligned_positions(skeleton, _with_gt_heading(est, gt)), rate_hz)
    jg = _jerk(_root_aligned_positions(skeleton, np.asarray(gt, dtype=np.float64)), rate_hz)
    return float(je / jg) if jg > 0 else float("nan")


def _motion_signals(q: NDArray[np.float64], ref: NDArray[np.float64]) -> NDArray[np.float64]:
    """(n, 3J) rotation vectors ``log(ref* q)`` of every joint (root tilt only), mean-removed."""
    s = quat.log(quat.multiply(quat.conjugate(ref)[None], _tilt(q))).reshape(len(q), -1)
    return s - s.mean(axis=0)


def lag_ms(est: NDArray[np.float64], gt: NDArray[np.float64], rate_hz: float = 60.0,
           max_lag_s: float = 0.5) -> float:
    """How far the estimate trails the motion (ms, positive = late; docs/model.md, "lag_ms").

    The delay that best aligns the estimated with the true joint trajectories: the normalised
    cross-correlation (Pearson) of all joints' mean-removed rotation vectors (relative to the
    mocap's mean pose, root tilt only) at every whole-frame delay within ``max_lag_s`` (at most
    a third of the clip), always over the same mocap frames (the clip less that many at each
    end), so that delaying the estimate by d frames moves the whole curve by d; of its peaks
    at least half as high as the highest, the one nearest zero (walking correlates again a
    cycle or half a cycle later, and that peak can be higher);
    refined to a fraction of a frame by the parabola through the peak and its two neighbours.
    NaN when the estimate hardly moves (rms motion under a tenth of the mocap's, e.g. the
    mean pose) or never correlates positively with the motion."""
    est = np.asarray(est, dtype=np.float64)
    gt = np.asarray(gt, dtype=np.float64)
    ref = quat.mean_quaternion(_tilt(gt), axis=0)
    sg, se = _motion_signals(gt, ref), _motion_signals(est, ref)
    n = len(sg)
    # the motion compared is the same frames at every delay (the clip less m frames at each
    # end, at least a third of it): a pure delay of the estimate then moves the whole curve,
    # and what falls off the clip's ends cannot tilt it
    m = min(int(round(max_lag_s * rate_hz)), (n - 1) // 3)
    if m < 1:
        return 0.0
    eg = float(np.mean(sg * sg))
    # an estimate that moves less than a tenth of the motion (rms) has no lag to speak of
    if not (eg > 1e-12 and np.mean(se * se) > 1e-2 * eg):
        return float("nan")
    lags = np.arange(-m, m + 1)
    c = np.zeros(len(lags))
    b = sg[m:n - m]
    bb = np.sum(b * b)  # the same mocap frames at every delay
    for i, lag in enumerate(lags):
        # estimate late by `lag`: est[t + lag] ~ gt[t]; normalised (Pearson), so an exact
        # copy scores 1 at its true delay and nothing scores higher
        a = se[m + lag:n - m + lag]
        den = np.sqrt(np.sum(a * a) * bb)
        c[i] = np.sum(a * b) / den if den > 0 else 0.0
    top = float(c.max())
    if not top > 0.0:
        return float("nan")
    inner = np.arange(1, len(c) - 1)
    peaks = inner[(c[inner] >= c[inner - 1]) & (c[inner] >= c[inner + 1])
                  & (c[inner] >= 0.5 * top)]
    best = int(peaks[np.argmin(np.abs(lags[peaks]))]) if len(peaks) else int(np.argmax(c))
    frac = 0.0
    if 0 < best < len(c) - 1:
        curv = c[best - 1] - 2.0 * c[best] + c[best + 1]
        if curv < 0.0:
            frac = float(np.clip(0.5 * (c[best - 1] - c[best + 1]) / curv, -0.5, 0.5))
    return float(1000.0 * (lags[best] + frac) / rate_hz)


def clip_metrics(skeleton: Skeleton, est: NDArray[np.float64], gt: NDArray[np.float64],
                 rate_hz: float = 60.0, step_times_s: NDArray[np.float64] | None = None
                 ) -> dict[str, Any]:
    """All metrics of one clip; ``step_times_s`` are single-frame streaming step durations."""
    est = np.asarray(est, dtype=np.float64)
    gt = np.asarray(gt, dtype=np.float64)
    if est.shape != gt.shape:
        raise ValueError(f"estimate {est.shape} and ground truth {gt.shape} differ in shape")
    out: dict[str, Any] = {
        "frames": int(len(gt)),
        "angle_err_deg": float(angle_errors_deg(est, gt).mean()),
        "rms_eq4_rad": rms_eq4_rad(est, gt),
        "pos_err_cm": position_error_cm(skeleton, est, gt),
        "jitter_ratio": jitter_ratio(skeleton, est, gt, rate_hz),
        "lag_ms": lag_ms(est, gt, rate_hz),
    }
    if step_times_s is not None and len(step_times_s):
        ms = 1000.0 * np.asarray(step_times_s)
        out["predict_ms_p50"] = float(np.percentile(ms, 50))
        out["predict_ms_p99"] = float(np.percentile(ms, 99))
    else:
        out["predict_ms_p50"] = out["predict_ms_p99"] = float("nan")
    return out


def summarise(clips: list[dict[str, Any]]) -> dict[str, Any]:
    """Overall metrics: frame-weighted means of the per-clip values (lag and timing: the
    frame-weighted mean of per-clip values too)."""
    n = np.array([c["frames"] for c in clips], dtype=np.float64)
    out: dict[str, Any] = {"frames": int(n.sum())}
    for k in METRIC_KEYS[1:]:
        v = np.array([c[k] for c in clips], dtype=np.float64)
        ok = np.isfinite(v)
        out[k] = float(np.sum(v[ok] * n[ok]) / n[ok].sum()) if ok.any() else float("nan")
    return out
