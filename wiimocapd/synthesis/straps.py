"""Straps anywhere: how far a worn sensor is off the training layout's nominal place.

People strap a Wii Remote rolled 30-45° about the forearm, nearer the elbow or the wrist, and a
Nunchuk wherever its cable allows; synthesis reproduces that (``wiimocapd synth --strap-roll-deg
--strap-tilt-deg --strap-slide``) so the mounting calibration can be measured against it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from ..layout import SensorLayout


@dataclass(frozen=True)
class StrapPlacement:
    """Where the straps really are: per sensor a rotation off the nominal frame (device axes)
    and a position along the bone (fraction from ``joint``)."""

    rotation: NDArray[np.float64]  # (n_sensors, 3, 3)
    fraction: NDArray[np.float64]  # (n_sensors,)

    def to_json(self) -> dict[str, object]:
        return {"rotation": np.round(self.rotation, 6).tolist(),
                "fraction": np.round(self.fraction, 4).tolist()}


def draw_straps(layout: SensorLayout, rng: np.random.Generator, roll_deg: float = 0.0,
                tilt_deg: float = 0.0, slide: float = 0.0) -> StrapPlacement:
    """Each sensor rolled about its bone (device +Y) by U(-roll, roll), tilted off the bone by
    U(0, tilt) about a random axis across it, and moved along the bone by U(-slide, slide) of
    its length (kept within 5-95 % of the bone)."""
    n = len(layout)
    roll = np.deg2rad(rng.uniform(-roll_deg, roll_deg, n))
    tilt = np.deg2rad(rng.uniform(0.0, tilt_deg, n))
    phi = rng.uniform(0.0, 2 * np.pi, n)
    across = np.stack([np.cos(phi), np.zeros(n), np.sin(phi)], axis=1)
    rot = (Rotation.from_rotvec(across * tilt[:, None])
           * Rotation.from_rotvec(np.array([0.0, 1.0, 0.0]) * roll[:, None])).as_matrix()
    base = np.array([s.fraction for s in layout.sensors])
    frac = np.clip(base + rng.uniform(-slide, slide, n), 0.05, 0.95)
    return StrapPlacement(rot, frac)
