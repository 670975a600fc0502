"""Named, seeded error models for virtual sensors (every number's source is in docs/sensors.md).

A profile has two halves. The *sensor* half (range, bias, gain, noise, mounting error) turns true
specific force into what the accelerometer chip outputs, in g; it is applied by
:class:`NoisyAccelSource`. The *link* half (report rate, jitter, loss, bursts, spikes) belongs to
the Bluetooth side and is handed to the simulated Wii Remote, which also quantises through its
own calibration to 10-bit counts exactly as the hardware does.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from ..errors import ConfigError


@dataclass(frozen=True)
class ErrorProfile:
    """All parameters of one error model.

    Attributes
    ----------
    remote_range_g, nunchuk_range_g : float
        Saturation of the Wii Remote's ADXL330 and the Nunchuk's LIS3L02AL, per axis.
    bias_sd_g : float
        Per-axis zero-g offset left after factory calibration (drawn once per session).
    gain_sd : float
        Per-axis relative sensitivity error left after calibration (drawn once per session).
    noise_sd_g : float
        White noise per sample (chip noise plus strap vibration).
    mount_error_deg : float
        Standard deviation of the strap misalignment, a random rotation per sensor per session.
    rate_hz, jitter_s, loss, burst_rate_hz, burst_stall_s, spike_rate
        Bluetooth link: report rate, arrival jitter (s.d.), report loss probability, stalls
        per second, stall length, and rate of corrupted accelerometer bytes per report.
    """

    name: str
    remote_range_g: float = 3.4
    nunchuk_range_g: float = 2.0
    bias_sd_g: float = 0.0
    gain_sd: float = 0.0
    noise_sd_g: float = 0.0
    mount_error_deg: float = 0.0
    rate_hz: float = 100.0
    jitter_s: float = 0.0
    loss: float = 0.0
    burst_rate_hz: float = 0.0
    burst_stall_s: float = 0.0
    spike_rate: float = 0.0

    def to_json(self) -> dict[str, object]:
        return asdict(self)


PROFILES: dict[str, ErrorProfile] = {
    # Ideal sensor on an ideal link: only the hardware's own range and 10-bit quantisation remain.
    "clean": ErrorProfile("clean"),
    # What a worn, factory-calibrated Wii Remote over a PC Bluetooth stack gives (docs/sensors.md).
    "realistic": ErrorProfile(
        "realistic", bias_sd_g=0.02, gain_sd=0.02, noise_sd_g=0.01, mount_error_deg=5.0,
        rate_hz=100.0, jitter_s=0.002, loss=0.02, burst_rate_hz=0.2, burst_stall_s=0.05,
        spike_rate=2e-4,
    ),
    # A bad day: loose straps, a congested 2.4 GHz band.
    "harsh": ErrorProfile(
        "harsh", bias_sd_g=0.05, gain_sd=0.05, noise_sd_g=0.03, mount_error_deg=12.0,
        rate_hz=95.0, jitter_s=0.004, loss=0.08, burst_rate_hz=0.5, burst_stall_s=0.12,
        spike_rate=1e-3,
    ),
}


def get_profile(name: str) -> ErrorProfile:
    """Look up a named profile, with a clear error listing the known ones."""
    try:
        return PROFILES[name]
    except KeyError:
        raise ConfigError(f"unknown sensor profile {name!r}; known: {', '.join(PROFILES)}"
                          ) from None


@dataclass(frozen=True)
class SensorErrors:
    """One session's draw of the per-sensor errors of a profile."""

    bias_g: NDArray[np.float64]  # (n_sensors, 3)
    gain: NDArray[np.float64]  # (n_sensors, 3)
    mount: NDArray[np.float64]  # (n_sensors, 3, 3)
    range_g: NDArray[np.float64]  # (n_sensors,)


def draw_sensor_errors(profile: ErrorProfile, kinds: list[str],
                       rng: np.random.Generator) -> SensorErrors:
    """Draw bias, gain and strap misalignment for each sensor of one session."""
    n = len(kinds)
    bias = rng.normal(0.0, profile.bias_sd_g, (n, 3)) if profile.bias_sd_g else np.zeros((n, 3))
    gain = 1.0 + (rng.normal(0.0, profile.gain_sd, (n, 3)) if profile.gain_sd
                  else np.zeros((n, 3)))
    if profile.mount_error_deg:
        rotvec = rng.normal(0.0, np.deg2rad(profile.mount_error_deg) / np.sqrt(3), (n, 3))
        mount = Rotation.from_rotvec(rotvec).as_matrix()
    else:
        mount = np.tile(np.eye(3), (n, 1, 1))
    ranges = np.array([profile.remote_range_g if k == "remote" else profile.nunchuk_range_g
                       for k in kinds])
    return SensorErrors(bias, gain, mount, ranges)


def corrupt(f_true_g: NDArray[np.float64], errs: SensorErrors, noise_sd_g: float,
            rng: np.random.Generator) -> NDArray[np.float64]:
    """Apply gain, bias, noise and saturation to true specific force (..., n_sensors, 3)."""
    f = f_true_g * errs.gain + errs.bias_g
    if noise_sd_g:
        f = f + rng.normal(0.0, noise_sd_g, f.shape)
    r = errs.range_g[:, None]
    return np.clip(f, -r, r)


def with_overrides(profile: ErrorProfile, **changes: float) -> ErrorProfile:
    """A copy of ``profile`` with some parameters changed."""
    overrides: dict[str, Any] = dict(changes)  # keys are field names only known at runtime
    return replace(profile, **overrides)
