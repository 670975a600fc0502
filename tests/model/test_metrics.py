"""Metrics on hand-made cases with known answers."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from wiimocapd.model import metrics
from wiimocapd.skeleton import quat
from wiimocapd.skeleton.jointset import JOINTS_18
from wiimocapd.skeleton.kinematics import Skeleton

FIXTURES = Path(__file__).resolve().parents[2] / "fixtures"


def _skeleton() -> Skeleton:
    offs = np.tile([0.0, 0.2, 0.0], (18, 1))
    return Skeleton(JOINTS_18.joints, JOINTS_18.parents, offs)


def _motion(n: int = 240, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    t = np.arange(n) / 60.0
    axes = rng.normal(size=(18, 3))
    ang = 0.5 * np.sin(2 * np.pi * 0.7 * t[:, None] + rng.uniform(0, 6, 18))
    return quat.from_axis_angle(np.broadcast_to(axes, (n, 18, 3)), ang)


def test_identical_is_zero():
    q = _motion()
    m = metrics.clip_metrics(_skeleton(), q, q)
    assert m["frames"] == 240
    for k in ("angle_err_deg", "rms_eq4_rad", "pos_err_cm"):
        assert m[k] == pytest.approx(0.0, abs=1e-6), k
    # the delay is exact to the frame; the parabola below a frame is within a 1,000th of one
    assert m["lag_ms"] == pytest.approx(0.0, abs=0.02)
    assert m["jitter_ratio"] == pytest.approx(1.0)
    assert set(metrics.METRIC_KEYS) <= set(m)


def test_constant_rotation_offset_gives_that_angle():
    q = _motion()
    off = quat.from_axis_angle([1.0, 0.0, 0.0], np.radians(10.0))
    est = q.copy()
    est[:, 1:] = quat.multiply(q[:, 1:], off)  # every joint but the root (heading is removed)
    err = metrics.angle_errors_deg(est, q)
    assert err[:, 1:].mean() == pytest.approx(10.0, abs=1e-6)
    assert err[:, 0].max() == pytest.approx(0.0, abs=1e-6)
    assert metrics.angle_errors_deg(-est, q)[:, 1:].mean() == pytest.approx(10.0, abs=1e-6)


def test_root_heading_is_ignored():
    q = _motion()
    est = q.copy()
    est[:, 0] = quat.multiply(quat.from_axis_angle([0, 1, 0], 1.3), q[:, 0])
    assert metrics.angle_errors_deg(est, q).max() == pytest.approx(0.0, abs=1e-6)
    assert metrics.position_error_cm(_skeleton(), est, q) == pytest.approx(0.0, abs=1e-6)


def test_eq4_wraps_angles():
    a = quat.from_euler([[np.radians(179.0), 0, 0]], "ZXY")
    b = quat.from_euler([[np.radians(-179.0), 0, 0]], "ZXY")
    qa = np.tile(quat.identity(), (1, 18, 1))
    qb = qa.copy()
    qa[:, 5], qb[:, 5] = a, b
    want = np.sqrt(np.radians(2.0) ** 2 / 54)
    assert metrics.rms_eq4_rad(qa, qb) == pytest.approx(want, rel=1e-6)


def test_lag_of_a_delayed_estimate():
    # the held first (last) frames make the correlation slightly asymmetric: 0.5 ms of bias
    q = _motion(n=400)
    late = np.concatenate([np.repeat(q[:1], 6, axis=0), q[:-6]])  # 6 frames = 100 ms late
    assert metrics.lag_ms(late, q) == pytest.approx(100.0, abs=1.0)
    early = np.concatenate([q[6:], np.repeat(q[-1:], 6, axis=0)])
    assert metrics.lag_ms(early, q) == pytest.approx(-100.0, abs=1.0)


def test_lag_is_the_correlation_peak_nearest_zero():
    """Periodic motion (a gait) correlates again a cycle later, and that peak can be the
    higher one: here the estimate is a mix of the motion 3 frames late and, stronger, 27 frames
    late; the reported lag is the nearer peak, ~50 ms (the two overlapping peaks move the
    interpolated maximum by a few ms: 46.6 ms), not 450 ms. A peak under half the highest is not a
    lag (a 20 % echo 2 frames early); a constant estimate has none."""
    rng = np.random.default_rng(1)
    kernel = np.hanning(15)
    ang = np.stack([np.convolve(rng.normal(size=720), kernel, "same") for _ in range(18)], 1)
    ang *= 0.3 / ang.std()

    def motion(delay):
        return quat.from_axis_angle(np.broadcast_to([1.0, 0.0, 0.0], (600, 18, 3)),
                                    ang[100 - delay:700 - delay])

    est = quat.exp(0.6 * quat.log(motion(3)) + 1.0 * quat.log(motion(27)))
    assert metrics.lag_ms(est, motion(0)) == pytest.approx(50.0, abs=4.0)
    echo = quat.exp(1.0 * quat.log(motion(20)) + 0.2 * quat.log(motion(-2)))
    assert metrics.lag_ms(echo, motion(0)) == pytest.approx(1000.0 * 20 / 60, abs=1.0)
    assert np.isnan(metrics.lag_ms(np.repeat(motion(0)[:1], 600, axis=0), motion(0)))
    assert metrics.lag_ms(motion(0), motion(0)) == pytest.approx(0.0, abs=0.02)


def test_jitter_ratio_grows_with_noise():
    q = _motion()
    noisy = quat.normalize(q + np.random.default_rng(1).normal(0, 0.01, q.shape))
    assert metrics.jitter_ratio(_skeleton(), noisy, q) > 3.0


def test_summarise_is_frame_weighted():
    rows = [{k: 1.0 for k in metrics.METRIC_KEYS} | {"frames": 10},
            {k: 4.0 for k in metrics.METRIC_KEYS} | {"frames": 30}]
    s = metrics.summarise(rows)
    assert s["frames"] == 40 and s["angle_err_deg"] == pytest.approx(3.25)


def _delayed(q: np.ndarray, frames: float) -> np.ndarray:
    """``q`` played ``frames`` frames late (a fraction: slerp between frames), the first held."""
    src = np.clip(np.arange(len(q)) - frames, 0, len(q) - 1)
    i0 = np.floor(src).astype(int)
    i1 = np.minimum(i0 + 1, len(q) - 1)
    return quat.slerp(q[i0], q[i1], np.broadcast_to((src - i0)[:, None], q.shape[:2]))


@pytest.mark.parametrize("delay_ms", [50.0, 25.0, 40.0, -50.0, 0.0])
def test_lag_reads_a_known_delay_of_real_motion(delay_ms):
    """The known-delay check on recorded human motion (the demo clip: a walk, periodic, so
    the correlation peaks again half a cycle on): the poses played ``delay_ms`` late read
    ``delay_ms`` within 1 ms, a 17th of a frame, also between frames (25, 40 ms) and early."""
    from wiimocapd.synthesis.takes import load_take

    gt = load_take(FIXTURES / "demo.gt.bvh").pose.local_rotations
    est = _delayed(gt, delay_ms * 60.0 / 1000.0)
    assert metrics.lag_ms(est, gt) == pytest.approx(delay_ms, abs=1.0)


def test_lag_of_a_delayed_noisy_estimate_is_the_delay():
    """An estimate is not a copy: 50 ms late with a smooth error of ~9° per joint (the size of
    a model's) and a constant bias, it still reads 50 ms (within 2 ms); at 0 ms it reads 0."""
    from wiimocapd.synthesis.takes import load_take

    gt = load_take(FIXTURES / "demo.gt.bvh").pose.local_rotations
    rng = np.random.default_rng(3)
    kernel = np.hanning(9) / np.hanning(9).sum()
    err = np.stack([np.convolve(rng.normal(size=len(gt)), kernel, "same")
                    for _ in range(18 * 3)], 1).reshape(len(gt), 18, 3)
    err *= np.radians(9.0) / np.linalg.norm(err, axis=-1).mean()
    bias = quat.from_axis_angle([0.0, 0.0, 1.0], np.radians(5.0))
    for delay_ms in (50.0, 0.0):
        est = quat.multiply(quat.multiply(_delayed(gt, delay_ms * 0.06), quat.exp(err)),
                            bias)
        assert np.degrees(quat.geodesic_angle(est, _delayed(gt, delay_ms * 0.06))).mean() > 8
        assert metrics.lag_ms(est, gt) == pytest.approx(delay_ms, abs=2.0)
