"""Smoothing filters: zero-phase lag/attenuation, causality, One Euro jitter vs lag."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import signal

from wiimocapd.model.smoothing import CausalLowPass, OneEuroFilter, ZeroPhaseLowPass

RATE = 60.0


def sine(freq_hz: float, seconds: float = 10.0) -> tuple[np.ndarray, np.ndarray]:
    t = np.arange(int(seconds * RATE)) / RATE
    return t, np.sin(2 * np.pi * freq_hz * t)


def lag_frames(a: np.ndarray, b: np.ndarray, max_lag: int = 20) -> int:
    """Shift (frames) that best aligns b to a; positive = b lags a."""
    lags = range(-max_lag, max_lag + 1)
    scores = [np.dot(a[max_lag:-max_lag], np.roll(b, -k)[max_lag:-max_lag]) for k in lags]
    return list(lags)[int(np.argmax(scores))]


# -- zero-phase ----------------------------------------------------------------------------------

def test_zero_phase_has_no_lag_below_cutoff():
    _, x = sine(1.0)
    y = ZeroPhaseLowPass(cutoff_hz=6.0, rate_hz=RATE).filter(x)
    assert lag_frames(x, y) == 0
    mid = slice(60, -60)
    assert np.abs(y[mid] - x[mid]).max() < 0.01


def test_zero_phase_attenuates_above_cutoff():
    _, x = sine(20.0)
    y = ZeroPhaseLowPass(cutoff_hz=6.0, rate_hz=RATE).filter(np.c_[x, 2 * x])
    assert y.shape == (600, 2)
    assert np.abs(y[60:-60]).max() < 0.05 * 2


@pytest.mark.parametrize("n", [0, 1, 2, 3, 5, 11])
def test_zero_phase_handles_short_sequences(n):
    x = np.linspace(0, 1, n)
    y = ZeroPhaseLowPass().filter(x)
    assert y.shape == (n,)
    c = ZeroPhaseLowPass().filter(np.full((n, 3), 2.5))
    np.testing.assert_allclose(c, 2.5)


def test_cutoff_must_be_below_nyquist():
    with pytest.raises(ValueError, match="Nyquist"):
        ZeroPhaseLowPass(cutoff_hz=30.0, rate_hz=60.0).filter(np.zeros(10))
    with pytest.raises(ValueError, match="Nyquist"):
        CausalLowPass(cutoff_hz=40.0)(np.zeros(2))


# -- causal low-pass -----------------------------------------------------------------------------

def step(n: int = 120, at: int = 60, width: int = 3) -> np.ndarray:
    x = np.zeros((n, width))
    x[at:] = 1.0
    return x


@pytest.mark.parametrize("order", [1, 2, 4])
def test_causal_step_response_has_no_pre_ringing(order):
    x = step()
    y = CausalLowPass(cutoff_hz=6.0, rate_hz=RATE, order=order).filter(x)
    np.testing.assert_array_equal(y[:60], 0.0)
    assert y[60, 0] < 0.5 and abs(y[-1, 0] - 1.0) < 1e-3
    # the zero-phase filter, by contrast, reacts before the step
    assert np.abs(ZeroPhaseLowPass().filter(x)[55:60]).max() > 1e-3


def test_causal_output_depends_only_on_past_inputs():
    rng = np.random.default_rng(0)
    x = rng.normal(size=(200, 4))
    x2 = x.copy()
    x2[101:] = rng.normal(size=(99, 4)) * 10
    for make in (lambda: CausalLowPass(), lambda: OneEuroFilter(min_cutoff_hz=1.0, beta=0.5)):
        a, b = make().filter(x), make().filter(x2)
        np.testing.assert_array_equal(a[:101], b[:101])
        assert not np.allclose(a[101:], b[101:])


def test_causal_frame_by_frame_equals_sequence_and_scipy():
    rng = np.random.default_rng(1)
    x = rng.normal(size=(50, 3))
    f = CausalLowPass(cutoff_hz=5.0, rate_hz=RATE, order=3)
    per_frame = np.array([f(v) for v in x])
    seq = CausalLowPass(cutoff_hz=5.0, rate_hz=RATE, order=3).filter(x)
    sos = signal.butter(3, 5.0, fs=RATE, output="sos")
    ref, _ = signal.sosfilt(sos, x, axis=0, zi=signal.sosfilt_zi(sos)[:, :, None] * x[0])
    np.testing.assert_allclose(per_frame, ref, atol=1e-12)
    np.testing.assert_allclose(seq, ref, atol=1e-12)
    # filter() continues the state of the per-frame calls
    more = rng.normal(size=(10, 3))
    cont = f.filter(more)
    full = CausalLowPass(cutoff_hz=5.0, rate_hz=RATE, order=3).filter(np.vstack([x, more]))
    np.testing.assert_allclose(cont, full[50:], atol=1e-12)


def test_causal_constant_passes_and_reset_restarts():
    f = CausalLowPass()
    np.testing.assert_allclose(f.filter(np.full((20, 2), 3.0)), 3.0)
    f.reset()
    np.testing.assert_allclose(f(np.array([-1.0, 5.0])), [-1.0, 5.0])
    with pytest.raises(ValueError, match="expected 2 features, got 3"):
        f(np.zeros(3))


def test_causal_attenuates_above_cutoff():
    _, x = sine(20.0)
    y = CausalLowPass(cutoff_hz=6.0, rate_hz=RATE, order=2).filter(x)
    assert np.abs(y[60:]).max() < 0.15


# -- One Euro ------------------------------------------------------------------------------------

def reference_one_euro(x, rate, mincutoff, beta, dcutoff):
    """Scalar 1€ filter from the published pseudocode (previous filtered value in dx)."""

    def alpha(cutoff):
        return 1.0 / (1.0 + (1.0 / (2 * math.pi * cutoff)) * rate)

    out, x_hat, dx_hat = [], None, 0.0
    for v in x:
        if x_hat is None:
            x_hat = v
        else:
            dx = (v - x_hat) * rate
            dx_hat = alpha(dcutoff) * dx + (1 - alpha(dcutoff)) * dx_hat
            a = alpha(mincutoff + beta * abs(dx_hat))
            x_hat = a * v + (1 - a) * x_hat
        out.append(x_hat)
    return np.array(out)


def test_one_euro_matches_the_scalar_reference():
    rng = np.random.default_rng(2)
    x = np.cumsum(rng.normal(size=300)) * 0.1
    ours = OneEuroFilter(rate_hz=100.0, min_cutoff_hz=1.2, beta=0.3, speed="feature").filter(x)
    np.testing.assert_allclose(ours, reference_one_euro(x, 100.0, 1.2, 0.3, 1.0), atol=1e-12)
    # one feature: vector and per-feature speed coincide
    vec = OneEuroFilter(rate_hz=100.0, min_cutoff_hz=1.2, beta=0.3).filter(x)
    np.testing.assert_allclose(vec, ours, atol=1e-12)


def test_one_euro_reduces_jitter_on_a_noisy_constant():
    rng = np.random.default_rng(3)
    x = 1.0 + 0.05 * rng.normal(size=(600, 3))
    y = OneEuroFilter(rate_hz=RATE, min_cutoff_hz=1.0, beta=0.0).filter(x)
    assert y[60:].std(axis=0).max() < x[60:].std(axis=0).min() / 3
    np.testing.assert_array_equal(y[0], x[0])  # first frame passes through


def test_one_euro_lags_little_on_a_fast_ramp():
    t = np.arange(300) / RATE
    x = np.c_[5.0 * t, -5.0 * t]
    slow = OneEuroFilter(rate_hz=RATE, min_cutoff_hz=1.0, beta=0.0).filter(x)
    fast = OneEuroFilter(rate_hz=RATE, min_cutoff_hz=1.0, beta=2.0).filter(x)
    lag_slow = np.abs(slow[150:] - x[150:]).mean()
    lag_fast = np.abs(fast[150:] - x[150:]).mean()
    assert lag_fast < 0.15 * lag_slow
    assert lag_fast < 0.1


def test_one_euro_vector_speed_couples_the_features():
    rng = np.random.default_rng(4)
    t = np.arange(300) / RATE
    x = np.c_[10.0 * t, 0.05 * rng.normal(size=300)]
    vec = OneEuroFilter(rate_hz=RATE, beta=1.0, speed="vector").filter(x)
    per = OneEuroFilter(rate_hz=RATE, beta=1.0, speed="feature").filter(x)
    # the fast feature 0 opens the shared cutoff, so the still feature 1 is smoothed less
    assert vec[60:, 1].std() > 1.5 * per[60:, 1].std()


def test_one_euro_timestamps_and_reset():
    x = np.array([0.0, 1.0, 1.0])
    nominal = OneEuroFilter(rate_hz=100.0).filter(x)
    stamped = OneEuroFilter(rate_hz=100.0).filter(x, t=[0.0, 0.01, 0.02])
    np.testing.assert_allclose(stamped, nominal)
    slower = OneEuroFilter(rate_hz=100.0).filter(x, t=[0.0, 0.05, 0.10])
    assert slower[1] > nominal[1]  # a longer period lets more of the change through
    repeated = OneEuroFilter(rate_hz=100.0).filter(x, t=[0.0, 0.0, 0.01])
    np.testing.assert_allclose(repeated[1], nominal[1])  # non-increasing t -> 1/rate_hz
    f = OneEuroFilter()
    f.filter(np.ones((5, 2)))
    f.reset()
    np.testing.assert_array_equal(f(np.array([7.0, 8.0])), [7.0, 8.0])


def test_filters_are_stateless_until_first_call():
    for cls, kw in [(OneEuroFilter, dict(rate_hz=100.0, beta=0.1)),
                    (CausalLowPass, dict(cutoff_hz=4.0)),
                    (ZeroPhaseLowPass, dict(order=3))]:
        f = cls(**kw)
        assert set(vars(f)) == set(f.get_params())
        assert all(f.get_params()[k] is v for k, v in kw.items())
    f = OneEuroFilter()
    f(np.zeros(2))
    assert set(vars(f)) > set(f.get_params())
    f.reset()
    assert set(vars(f)) == set(f.get_params())


def test_filter_parameter_and_shape_errors():
    for bad in [dict(min_cutoff_hz=0.0), dict(beta=-1.0), dict(rate_hz=-5.0), dict(speed="x")]:
        with pytest.raises(ValueError, match="expected"):
            OneEuroFilter(**bad)(np.zeros(2))
    with pytest.raises(ValueError, match="expected one frame"):
        OneEuroFilter()(np.zeros((2, 2)))
    with pytest.raises(ValueError, match="expected a positive int"):
        CausalLowPass(order=0)(np.zeros(2))
    with pytest.raises(ValueError, match="expected shape"):
        ZeroPhaseLowPass().filter(np.zeros((2, 2, 2)))
