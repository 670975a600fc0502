"""The [smoothing] section chooses the live stream's filter (the daemon's estimator)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from wiimocapd.config import SmoothingConfig, parse_config
from wiimocapd.daemon import fit_model, live_filter
from wiimocapd.model.runtime import load_pose_model

MODEL = Path(__file__).resolve().parent.parent / "wiimocapd" / "data" / "default-model.npz"


@pytest.fixture(scope="module")
def fitted():
    model = load_pose_model(MODEL)
    return fit_model(model, MODEL, parse_config({}).controllers.sensor_names)


@pytest.fixture(scope="module")
def frames(fitted):
    """Two seconds of swinging limbs: the model's mean frame plus slow and fast sines."""
    m = fitted.model
    t = np.arange(120)[:, None] / 60.0
    return (m.x_mean[None, :] + 0.3 * np.sin(2 * np.pi * 0.8 * t + np.arange(24))
            + 0.1 * np.sin(2 * np.pi * 7.0 * t + 3 * np.arange(24)))


def _stream(fitted, X, smoothing):
    config = None if smoothing is None else dataclasses.replace(parse_config({}),
                                                                smoothing=smoothing)
    st = fitted.new_stream(config)
    return np.stack([st.step(x.reshape(8, 3), np.ones(8, bool)).quat for x in X])


def test_model_filter_is_the_default_and_the_models_own(fitted, frames):
    assert parse_config({}).smoothing.filter == "model"
    want = fitted.model.predict(frames, smooth="causal")
    np.testing.assert_allclose(_stream(fitted, frames, SmoothingConfig()), want, atol=1e-5)


def test_none_and_butterworth_filters(fitted, frames):
    m = fitted.model
    np.testing.assert_allclose(_stream(fitted, frames, SmoothingConfig(filter="none")),
                               m.predict(frames, smooth="none"), atol=1e-5)
    own = m.causal_cutoff_hz
    try:
        m.causal_cutoff_hz = 9.0
        want = m.predict(frames, smooth="causal")
    finally:
        m.causal_cutoff_hz = own
    got = _stream(fitted, frames, SmoothingConfig(filter="butterworth", cutoff_hz=9.0))
    np.testing.assert_allclose(got, want, atol=1e-5)
    assert np.abs(got - m.predict(frames, smooth="causal")).max() > 1e-3


def test_one_euro_filter_smooths_the_stream(fitted, frames):
    raw = fitted.model.predict(frames, smooth="none")
    q = _stream(fitted, frames, SmoothingConfig(filter="one_euro", min_cutoff_hz=1.0, beta=0.0))
    np.testing.assert_allclose(np.linalg.norm(q, axis=-1), 1.0, atol=1e-9)
    # a one-pole 1 Hz low-pass: the frame-to-frame change shrinks
    assert np.abs(np.diff(q, axis=0)).mean() < 0.5 * np.abs(np.diff(raw, axis=0)).mean()
    fast = _stream(fitted, frames, SmoothingConfig(filter="one_euro", min_cutoff_hz=1.0,
                                                   beta=50.0))
    assert np.abs(fast - raw).mean() < np.abs(q - raw).mean()  # beta: less lag when moving


def test_unknown_filter_is_refused(fitted):
    with pytest.raises(ValueError, match="smoothing.filter"):
        live_filter(SmoothingConfig(filter="kalman"), 60.0)


def test_a_capture_rate_other_than_the_models_is_warned(fitted):
    from structlog.testing import capture_logs

    with capture_logs() as logs:
        fitted.new_stream(parse_config({}))
        fitted.new_stream(parse_config({"capture": {"rate_hz": 50}}))
    assert [e["capture_rate_hz"] for e in logs if e["event"] == "rate_mismatch"] == [50.0]
