"""A simulated person wearing a simulated remote, who follows the calibration guidance.

Used by ``wiimocapd run --simulate``: the remote swings (``arm_swing_source``) until it rumbles
and lights the guidance (:mod:`wiimocapd.mounting.sequence`); then the wearer takes the pose the
LEDs ask for (LED1: the first pose, LED1+2: the second), holds it still, and goes back to
swinging when the result shows (all four LEDs, or the alternating refusal). It reads only what a
person would: the LEDs and rumble of its own remote. Its straps are off nominal by a fixed,
seeded rotation, so a calibration has something to find.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from .poses import POSES, expected_gravity, segment_of
from .sequence import ALL_LEDS

AccelSource = Callable[[float], tuple[Any, Any]]


class GuidedWearer:
    """Accel source of one slot: ``swing`` until guided, the guided poses while guided.

    ``remote`` is the SimulatedWiimote (set after it is built: it is given this source), read
    for ``leds`` (upper nibble) and ``rumble``.
    """

    def __init__(self, swing: AccelSource, sensors: tuple[str, str], rng: np.random.Generator,
                 strap_roll_deg: float = 30.0) -> None:
        self.swing = swing
        self.sensors = sensors
        self.remote: Any = None
        rolls = rng.uniform(-strap_roll_deg, strap_roll_deg, 2)
        tilts = rng.normal(0.0, np.deg2rad(3.0), (2, 3))
        self.straps = [Rotation.from_rotvec([0.0, np.deg2rad(r), 0.0]) * Rotation.from_rotvec(t)
                       for r, t in zip(rolls, tilts, strict=True)]
        self.following = False
        self.pose = 0
        self._rumbled = False

    def _reading(self, k: int) -> tuple[Any, Any]:
        out = []
        for name, strap in zip(self.sensors, self.straps, strict=True):
            if segment_of(name) is None:
                out.append((0.0, 0.0, 1.0))
                continue
            u = expected_gravity(name, POSES[k])
            out.append(tuple(strap.inv().apply(u)))  # a strap rotated by E reads E^T u
        return out[0], out[1]

    def __call__(self, t: float) -> tuple[Any, Any]:
        remote = self.remote
        if remote is not None:
            leds = (remote.leds >> 4) & 0xF
            rumble = bool(remote.rumble)
            if rumble and not self._rumbled and not self.following and leds in (0, 0b0001):
                self.following = True  # "it buzzed: follow the lights"
            self._rumbled = rumble
            if self.following:
                if leds in (ALL_LEDS, 0b0101, 0b1010):
                    self.following = False
                elif leds and leds & (leds + 1) == 0:  # LED1..k lit
                    self.pose = min(int(leds).bit_length(), len(POSES)) - 1
        if self.following:
            return self._reading(self.pose)
        return self.swing(t)


def guided_simulated_controllers(sensor_names: tuple[str, ...], **kwargs: Any) -> list[Any]:
    """Four simulated remotes (``simulated_controllers`` with ``kwargs``) worn by wearers who
    follow the guidance; slot i carries sensors ``2i`` and ``2i+1`` of ``sensor_names``."""
    from ..capture.sources import arm_swing_source, simulated_controllers

    seed = int(kwargs.get("seed", 0))
    wearers = [GuidedWearer(arm_swing_source(i), (sensor_names[2 * i], sensor_names[2 * i + 1]),
                            np.random.default_rng([seed, 19, i])) for i in range(4)]
    sims = simulated_controllers(4, lambda i: wearers[i], **kwargs)
    for wearer, sim in zip(wearers, sims, strict=True):
        wearer.remote = sim
    return sims
