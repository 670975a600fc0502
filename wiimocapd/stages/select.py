"""The first stage: the sensors in the model's order, and which of them the model may use."""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from ..capture.snapshot import SensorFrame
    from ..config import Config


class SensorSelection:
    """Reorders a frame from the capture's sensor order into the model's and sets
    ``available``: connected, and held for at most the model package's ``MAX_HELD_TICKS``
    (:func:`wiimocapd.model.runtime.frame_availability`, the rule the model was trained
    with), so a short hold (a lost report or two) keeps a sensor in use.

    The model may list the configured sensors in another order than the slots give them
    (``perm[i]`` is the capture index of the model's sensor ``i``); every model sensor must be
    captured (:func:`wiimocapd.daemon.model.fit_model` checks that before anything runs).
    """

    def __init__(self, capture_names: Sequence[str], model_names: Sequence[str]) -> None:
        from ..model.runtime import frame_availability

        self._availability = frame_availability
        capture = list(capture_names)
        missing = [n for n in model_names if n not in capture]
        if missing:
            raise ValueError(f"the model reads {', '.join(missing)}, which the capture lacks "
                             f"(captured: {', '.join(capture)})")
        self.perm = np.array([capture.index(n) for n in model_names], dtype=np.int64)
        self.identity = bool(len(self.perm) == len(capture)
                             and np.array_equal(self.perm, np.arange(len(capture))))

    def process(self, frame: SensorFrame) -> SensorFrame:
        available = self._availability(frame.connected, frame.ticks_since_fresh)
        if self.identity:
            return dataclasses.replace(frame, available=available)
        p = self.perm
        return dataclasses.replace(
            frame, accel_g=frame.accel_g[p], fresh=frame.fresh[p],
            ticks_since_fresh=frame.ticks_since_fresh[p], connected=frame.connected[p],
            n_samples=frame.n_samples[p], available=available[p],
            buttons=None if frame.buttons is None else frame.buttons[p])

    def reload(self, config: Config) -> None:
        """Nothing to take: the order is the model's and the rule the model package's."""
