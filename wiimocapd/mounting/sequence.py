"""The guided calibration sequence as a pure state machine on capture time.

After the start (buttons held, ``wiimocapd calibrate``, or the first-start prompt accepted) each
pose gets ``prepare_s`` to get into it, then ``hold_s`` held still, during which the raw
readings are collected; then the estimate runs once. What a person wearing the remotes can see
and feel is part of it: :meth:`GuidedSequence.indication` gives the LEDs and rumble for any time.

* prepare pose k: LEDs 1..k+1 blinking at 2 Hz; a 0.3 s rumble as it starts ("go");
* hold pose k: the same LEDs steady (hold still);
* done: all four LEDs and a 0.6 s rumble; refused: LEDs 1+3 / 2+4 alternating at 4 Hz and
  three short rumbles; for ``result_s``, then the slot LED again.

Times are the frames' capture times, so a replay runs the same sequence the live daemon ran.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from .estimate import CalibrationRefused, MountingResult, PoseHold, estimate_mounting
from .poses import POSES, CalibrationPose

#: Wii Remote buttons that start a calibration when held together (``Buttons.A | Buttons.B``,
#: the BB BB word of PROTOCOL §1.4): A on top, B underneath, pinched with one hand on a
#: strapped remote, and never pressed together by a strap.
TRIGGER_BUTTONS = 0x0008 | 0x0004
TRIGGER_NAME = "A+B"
TRIGGER_HOLD_S = 2.0

ALL_LEDS = 0b1111


@dataclass(frozen=True)
class SequenceTiming:
    """Seconds of each phase of the guided sequence."""

    prepare_s: float = 3.0
    hold_s: float = 2.0
    result_s: float = 2.0


@dataclass(frozen=True)
class Indication:
    """What one remote shows: LED mask (bit 0 = LED1; None = its slot's LED) and rumble."""

    leds: int | None = None
    rumble: bool = False


def blink_on(t: float, hz: float) -> bool:
    """On for the first half of each period."""
    return (t * hz) % 1.0 < 0.5


@dataclass
class GuidedSequence:
    """One run of the sequence, started at ``t0`` on the sensors at positions ``only``."""

    t0: float
    sensor_names: tuple[str, ...]
    only: tuple[int, ...]
    poses: tuple[CalibrationPose, ...] = POSES
    timing: SequenceTiming = field(default_factory=SequenceTiming)
    result: MountingResult | None = None
    error: CalibrationRefused | None = None
    _frames: list[list[tuple[NDArray[np.float64], NDArray[np.bool_]]]] = field(
        default_factory=list)

    def __post_init__(self) -> None:
        self._frames = [[] for _ in self.poses]

    @property
    def step_s(self) -> float:
        return self.timing.prepare_s + self.timing.hold_s

    @property
    def end_t(self) -> float:
        """When the last hold ends and the estimate runs."""
        return self.t0 + len(self.poses) * self.step_s

    @property
    def finished(self) -> bool:
        return self.result is not None or self.error is not None

    def phase(self, t: float) -> tuple[str, int, float]:
        """(``"prepare"``/``"hold"``/``"done"``/``"refused"``/``"estimating"``, pose index,
        seconds left in the phase)."""
        dt = t - self.t0
        k = math.floor(dt / self.step_s) if dt >= 0 else 0
        if k < len(self.poses):
            into = dt - k * self.step_s
            if into < self.timing.prepare_s:
                return "prepare", k, self.timing.prepare_s - into
            return "hold", k, self.step_s - into
        left = max(0.0, self.end_t + self.timing.result_s - t)
        if self.error is not None:
            return "refused", len(self.poses) - 1, left
        if self.result is not None:
            return "done", len(self.poses) - 1, left
        return "estimating", len(self.poses) - 1, 0.0

    def feed(self, t: float, accel_g: NDArray[np.float64], fresh: NDArray[np.bool_]) -> bool:
        """Collect one raw frame; runs the estimate once the last hold is over. True when it
        has just finished (``result`` or ``error`` is set)."""
        if self.finished:
            return False
        name, k, _ = self.phase(t)
        if name == "hold":
            self._frames[k].append((np.array(accel_g, dtype=np.float64), np.array(fresh)))
            return False
        if name != "estimating":
            return False
        holds = []
        for pose, frames in zip(self.poses, self._frames, strict=True):
            if frames:
                holds.append(PoseHold(pose, np.stack([a for a, _ in frames]),
                                      np.stack([f for _, f in frames])))
        try:
            self.result = estimate_mounting(self.sensor_names, holds, self.only)
        except CalibrationRefused as err:
            self.error = err
        return True

    def indication(self, t: float) -> Indication:
        """LEDs and rumble of every remote at ``t`` (None LEDs once the result has shown)."""
        name, k, left = self.phase(t)
        if name == "prepare":
            into = self.timing.prepare_s - left
            pattern = (1 << (k + 1)) - 1
            return Indication(pattern if blink_on(into, 2.0) else 0, into < 0.3)
        if name == "hold":
            return Indication((1 << (k + 1)) - 1, False)
        if name == "estimating":
            return Indication(ALL_LEDS, False)
        if left <= 0:
            return Indication(None, False)
        into = self.timing.result_s - left
        if name == "done":
            return Indication(ALL_LEDS, into < 0.6)
        return Indication(0b0101 if blink_on(into, 4.0) else 0b1010,
                          into < 0.9 and blink_on(into, 1 / 0.3))


class TriggerDetector:
    """Per remote: the trigger buttons held together for ``hold_s`` fires once, then needs a
    release before it can fire again."""

    def __init__(self, buttons: int = TRIGGER_BUTTONS, hold_s: float = TRIGGER_HOLD_S) -> None:
        self.buttons = buttons
        self.hold_s = hold_s
        self._since: dict[int, float | None] = {}
        self._fired: dict[int, bool] = {}

    def update(self, key: int, t: float, buttons: int) -> bool:
        """Feed remote ``key``'s button word at ``t``; True the moment the hold completes."""
        if buttons & self.buttons != self.buttons:
            self._since[key] = None
            self._fired[key] = False
            return False
        since = self._since.get(key)
        if since is None:
            self._since[key] = t
            return False
        if not self._fired.get(key) and t - since >= self.hold_s - 1e-9:
            self._fired[key] = True
            return True
        return False


def sequence_duration_s(timing: SequenceTiming | None = None,
                        poses: Sequence[CalibrationPose] = POSES) -> float:
    """Seconds from the start to the estimate."""
    timing = timing or SequenceTiming()
    return len(poses) * (timing.prepare_s + timing.hold_s)
