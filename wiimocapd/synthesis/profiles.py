"""Named, seeded error models for virtual sensors (every number's source is in docs/sensors.md).

A profile has two halves. The *sensor* half (range, bias, gain, noise, mounting error) turns true
specific force into what the accelerometer chip outputs, in g (:func:`corrupt`). The *link* half
(report rate, jitter, loss, bursts, spikes) belongs to the Bluetooth side: it is the link profile
of the same name in :mod:`wiimocapd.transports.link_profiles`, handed to the simulated Wii Remote,
which also quantises through its own calibration to 10-bit counts exactly as the hardware does.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from ..errors import ConfigError
from ..transports.link_profiles import link_profile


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
    link : str
        The link profile (``transports.link_profiles``): report rate, arrival jitter, report
        loss, stalls, corrupted accelerometer bytes, bring-up impairments.
    """

    name: str
    remote_range_g: float = 3.4
    nunchuk_range_g: float = 2.0
    bias_sd_g: float = 0.0
    gain_sd: float = 0.0
    noise_sd_g: float = 0.0
    mount_error_deg: float = 0.0
    link: str = "clean"

    def simulator_kwargs(self) -> dict[str, Any]:
        """The SimulatedWiimote keyword arguments of the link half; the count noise
        (``noise_raw``) is left out: the sensor half models the chip's noise."""
        kwargs = link_profile(self.link)
        kwargs.pop("noise_raw", None)
        return kwargs

    @property
    def rate_hz(self) -> float:
        return float(self.simulator_kwargs().get("rate_hz", 100.0))

    @property
    def loss(self) -> float:
        return float(self.simulator_kwargs().get("loss", 0.0))

    @property
    def burst_rate_hz(self) -> float:
        return float(self.simulator_kwargs().get("burst_rate_hz", 0.0))

    @property
    def burst_stall_s(self) -> float:
        return float(self.simulator_kwargs().get("burst_ms", 0.0)) / 1000.0

    def to_json(self) -> dict[str, object]:
        link = self.simulator_kwargs()
        out: dict[str, object] = {
            "name": self.name, "remote_range_g": self.remote_range_g,
            "nunchuk_range_g": self.nunchuk_range_g, "bias_sd_g": self.bias_sd_g,
            "gain_sd": self.gain_sd, "noise_sd_g": self.noise_sd_g,
            "mount_error_deg": self.mount_error_deg, "rate_hz": self.rate_hz,
            "jitter_s": float(link.pop("jitter_s", 0.0)), "loss": self.loss,
            "burst_rate_hz": self.burst_rate_hz, "burst_stall_s": self.burst_stall_s,
            "spike_rate": float(link.pop("spike_rate", 0.0)),
        }
        for key in ("rate_hz", "loss", "burst_rate_hz", "burst_ms"):
            link.pop(key, None)
        return {**out, **link}  # the bring-up impairments of a link that has them


PROFILES: dict[str, ErrorProfile] = {
    # Ideal sensor on an ideal link: only the hardware's own range and 10-bit quantisation remain.
    "clean": ErrorProfile("clean"),
    # What a worn, factory-calibrated Wii Remote over a PC Bluetooth stack gives (docs/sensors.md).
    "realistic": ErrorProfile(
        "realistic", bias_sd_g=0.02, gain_sd=0.02, noise_sd_g=0.01, mount_error_deg=5.0,
        link="realistic",
    ),
    # A bad day: loose straps, a congested 2.4 GHz band, a loose Nunchuk plug.
    "harsh": ErrorProfile(
        "harsh", bias_sd_g=0.05, gain_sd=0.05, noise_sd_g=0.03, mount_error_deg=12.0,
        link="harsh",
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
