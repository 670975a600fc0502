"""The 60 Hz snapshot buffer of the paper (section 4.2), with spike replacement (section 4.3).

Reader threads add calibrated samples as they arrive; a clock thread (or the offline driver)
calls :meth:`SnapshotBuffer.take` once per frame period. Per sensor a frame holds the mean of the
samples received since the previous snapshot, or the last value held when none came, with a
"ticks since fresh" count. This module does no I/O and reads no clock: times are passed in.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

#: Canonical sensor order of a frame: Wii Remotes on forearms and shins, Nunchuks on upper arms
#: and thighs (paper figure 2). Slot ``i`` carries sensors ``2i`` (remote) and ``2i+1`` (Nunchuk).
DEFAULT_SENSOR_NAMES: tuple[str, ...] = (
    "forearm_l", "upperarm_l", "forearm_r", "upperarm_r",
    "shin_l", "thigh_l", "shin_r", "thigh_r",
)

#: Largest plausible magnitude per axis, in g. The Wii Remote's ADXL330 saturates near +-3.4 g and
#: the Nunchuk's LIS3L02AL near +-2 g (ANCHORS section 7); a reading beyond these (plus a margin for
#: calibration spread) cannot be physical and is replaced like a spike.
REMOTE_RANGE_G = 3.8
NUNCHUK_RANGE_G = 2.6


@dataclass(frozen=True)
class SensorFrame:
    """One 60 Hz frame of all sensors.

    Attributes
    ----------
    t : float
        Tick time in seconds on the capture clock (recording time for replays).
    accel_g : ndarray of shape (n_sensors, 3)
        Specific force per sensor in its own axes, in g; held values where not fresh.
    fresh : ndarray of shape (n_sensors,), bool
        True where at least one sample arrived during this period.
    ticks_since_fresh : ndarray of shape (n_sensors,), int
        0 when fresh, else how many ticks the value has been held (large when never seen).
    connected : ndarray of shape (n_sensors,), bool
        False while the sensor's controller (or the Nunchuk) is absent.
    n_samples : ndarray of shape (n_sensors,), int
        How many samples were averaged.
    t_newest : float or None
        Arrival time (same clock as the samples' ``t``) of the newest sample averaged into this
        frame, over all sensors; None when no sensor was fresh. The daemon measures its
        report-arrival-to-publish latency from it.
    """

    t: float
    accel_g: NDArray[np.float64]
    fresh: NDArray[np.bool_]
    ticks_since_fresh: NDArray[np.int64]
    connected: NDArray[np.bool_]
    n_samples: NDArray[np.int64]
    t_newest: float | None = None

    def to_json(self, names: tuple[str, ...] | None = None) -> dict[str, object]:
        """A JSON-ready dict (the ``capture --jsonl`` line)."""
        out: dict[str, object] = {
            "t": round(self.t, 6),
            "accel_g": [[round(float(v), 5) for v in row] for row in self.accel_g],
            "fresh": [bool(f) for f in self.fresh],
            "ticks_since_fresh": [int(n) for n in self.ticks_since_fresh],
            "connected": [bool(c) for c in self.connected],
        }
        if names is not None:
            out["sensors"] = list(names)
        return out


@dataclass
class SpikeStats:
    """What the spike filter did, per sensor."""

    out_of_range: NDArray[np.int64]
    isolated: NDArray[np.int64]


@dataclass
class _SensorState:
    range_g: float
    last_good: NDArray[np.float64] | None = None
    pending: NDArray[np.float64] | None = None  # a suspicious sample waiting for its successor
    acc_sum: NDArray[np.float64] = field(default_factory=lambda: np.zeros(3))
    acc_n: int = 0
    held: NDArray[np.float64] = field(default_factory=lambda: np.zeros(3))
    ticks_since_fresh: int = 1 << 30
    connected: bool = False


class SpikeFilter:
    """Replaces impossible readings by an estimate from neighbouring data (paper section 4.3).

    A sample is *out of range* when any axis exceeds the sensor's physical range; it is replaced
    at once by the last good value (or dropped if there is none yet). A sample that jumps more
    than ``jump_g`` on some axis from the last good value is *suspect*: it waits for the next
    sample. If that one is back near the last good value the suspect was an isolated spike and is
    replaced by the mean of its two neighbours; otherwise it was a real step and both are kept.
    Normal samples therefore pass with no delay; only a suspect one costs one report period.
    """

    def __init__(self, jump_g: float = 3.0) -> None:
        self.jump_g = jump_g

    def feed(self, state: _SensorState, accel: NDArray[np.float64], stats: SpikeStats,
             index: int) -> list[NDArray[np.float64]]:
        """Push one sample; return the samples (0, 1 or 2) that are now final."""
        if not np.all(np.isfinite(accel)) or np.any(np.abs(accel) > state.range_g):
            stats.out_of_range[index] += 1
            if state.pending is not None:  # the suspect's successor is garbage: keep the suspect
                suspect, state.pending = state.pending, None
                state.last_good = suspect
                return [suspect]
            return [] if state.last_good is None else [state.last_good.copy()]
        if state.pending is not None:
            suspect, state.pending = state.pending, None
            before = state.last_good
            assert before is not None
            state.last_good = accel
            if np.max(np.abs(accel - before)) <= self.jump_g / 2:
                stats.isolated[index] += 1  # back where it was: the suspect was a lone spike
                return [(before + accel) / 2, accel]
            return [suspect, accel]  # a real step: keep both
        if state.last_good is not None and np.max(np.abs(accel - state.last_good)) > self.jump_g:
            state.pending = accel
            return []
        state.last_good = accel
        return [accel]


class SnapshotBuffer:
    """Thread-safe per-sensor accumulator that yields one :class:`SensorFrame` per tick.

    Parameters
    ----------
    sensor_names : tuple of str
        Frame order of the sensors.
    ranges_g : sequence of float, optional
        Physical range per sensor; default alternates Wii Remote / Nunchuk as in
        :data:`DEFAULT_SENSOR_NAMES`.
    jump_g : float
        Spike threshold of :class:`SpikeFilter`.
    """

    def __init__(self, sensor_names: tuple[str, ...] = DEFAULT_SENSOR_NAMES,
                 ranges_g: tuple[float, ...] | None = None, jump_g: float = 3.0) -> None:
        self.sensor_names = tuple(sensor_names)
        n = len(self.sensor_names)
        if ranges_g is None:
            ranges_g = tuple(REMOTE_RANGE_G if i % 2 == 0 else NUNCHUK_RANGE_G for i in range(n))
        if len(ranges_g) != n:
            raise ValueError(f"expected {n} ranges, got {len(ranges_g)}")
        self._states = [_SensorState(range_g=float(r)) for r in ranges_g]
        self._filter = SpikeFilter(jump_g)
        self._lock = threading.Lock()
        self.spikes = SpikeStats(np.zeros(n, np.int64), np.zeros(n, np.int64))
        self.n_ticks = 0
        self._newest_t: float | None = None  # arrival of the newest sample this period

    @property
    def n_sensors(self) -> int:
        return len(self._states)

    def index(self, name: str) -> int:
        """Position of a sensor in the frame."""
        return self.sensor_names.index(name)

    def add(self, sensor: int, t: float, accel_g: tuple[float, float, float] | NDArray[np.float64]
            ) -> None:
        """Add one calibrated sample of ``sensor`` that arrived at ``t`` (seconds)."""
        a = np.asarray(accel_g, dtype=np.float64).reshape(3)
        with self._lock:
            st = self._states[sensor]
            st.connected = True
            for s in self._filter.feed(st, a, self.spikes, sensor):
                st.acc_sum += s
                st.acc_n += 1
                if self._newest_t is None or t > self._newest_t:
                    self._newest_t = t

    def set_connected(self, sensor: int, connected: bool) -> None:
        """Mark a sensor present or absent (controller lost, Nunchuk unplugged)."""
        with self._lock:
            st = self._states[sensor]
            st.connected = connected
            if not connected:
                st.pending = None

    def take(self, t: float) -> SensorFrame:
        """Snapshot all sensors at tick time ``t`` and start the next period."""
        n = len(self._states)
        accel = np.empty((n, 3))
        fresh = np.zeros(n, bool)
        since = np.empty(n, np.int64)
        conn = np.empty(n, bool)
        counts = np.zeros(n, np.int64)
        with self._lock:
            for i, st in enumerate(self._states):
                if st.acc_n:
                    st.held = st.acc_sum / st.acc_n
                    counts[i] = st.acc_n
                    st.acc_sum = np.zeros(3)
                    st.acc_n = 0
                    st.ticks_since_fresh = 0
                    fresh[i] = True
                else:
                    st.ticks_since_fresh = min(st.ticks_since_fresh + 1, 1 << 30)
                accel[i] = st.held
                since[i] = st.ticks_since_fresh
                conn[i] = st.connected
            self.n_ticks += 1
            newest, self._newest_t = self._newest_t, None
        return SensorFrame(t=t, accel_g=accel, fresh=fresh, ticks_since_fresh=since,
                           connected=conn, n_samples=counts, t_newest=newest)
