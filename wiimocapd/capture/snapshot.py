"""The 60 Hz snapshot buffer of the paper (section 4.2), with spike replacement (section 4.3).

Reader threads add calibrated samples as they arrive; a clock thread (or the offline driver)
calls :meth:`SnapshotBuffer.take` once per frame period. Per sensor a frame holds the mean of the
samples received since the previous snapshot, or the last value held when none came, with a
"ticks since fresh" count. This module does no I/O and reads no clock: times are passed in.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from wiimocapd.layout import DEFAULT_LAYOUT, SensorLayout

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
    available : ndarray of shape (n_sensors,), bool, or None
        Which sensors the model may use; None until the first processing stage
        (:mod:`wiimocapd.stages`) has decided.
    buttons : ndarray of shape (n_sensors,), int, or None
        Buttons held at the tick on each sensor's device half (a Wii Remote's ``BB BB`` word on
        its remote sensor), as the reports said; they start the mounting calibration.
    """

    t: float
    accel_g: NDArray[np.float64]
    fresh: NDArray[np.bool_]
    ticks_since_fresh: NDArray[np.int64]
    connected: NDArray[np.bool_]
    n_samples: NDArray[np.int64]
    t_newest: float | None = None
    available: NDArray[np.bool_] | None = None
    buttons: NDArray[np.int64] | None = None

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


#: Jump (g, any axis, between consecutive samples) that makes a sample suspect. Garbage bytes land
#: anywhere in the counts range (about +-4.9 g for the Wii Remote, +-2.5 g for the Nunchuk), so
#: the Nunchuk needs the tighter threshold; real steps this large are kept (see SpikeFilter).
REMOTE_JUMP_G = 3.0
NUNCHUK_JUMP_G = 1.5


@dataclass
class _SensorState:
    range_g: float
    jump_g: float
    last_good: tuple[float, float, float] | None = None
    pending: tuple[float, float, float] | None = None  # a suspect sample awaiting its successor
    sx: float = 0.0
    sy: float = 0.0
    sz: float = 0.0
    acc_n: int = 0
    held: tuple[float, float, float] = (0.0, 0.0, 0.0)
    ticks_since_fresh: int = 1 << 30
    connected: bool = False
    buttons: int = 0

    def accumulate(self, v: tuple[float, float, float]) -> None:
        self.sx += v[0]
        self.sy += v[1]
        self.sz += v[2]
        self.acc_n += 1


def _jump(a: tuple[float, float, float], b: tuple[float, float, float]) -> float:
    return max(abs(a[0] - b[0]), abs(a[1] - b[1]), abs(a[2] - b[2]))


class SpikeFilter:
    """Replaces impossible readings by an estimate from neighbouring data (paper section 4.3).

    A sample is *out of range* when any axis exceeds the sensor's physical range; it is replaced
    at once by the last good value (or dropped if there is none yet). A sample that jumps more
    than the sensor's jump threshold on some axis from the last good value is *suspect*: it
    waits for the next sample. If that one is back near the last good value the suspect was an
    isolated spike and is replaced by the mean of its two neighbours; otherwise it was a real
    step and both are kept. Normal samples pass with no delay; only a suspect one costs one
    report period. Plain floats, not numpy: this runs for every report.
    """

    @staticmethod
    def normal(state: _SensorState, x: float, y: float, z: float) -> bool:
        """The common case, final at once: in range, no jump from the last good value, nothing
        waiting (False for NaN)."""
        r, last, j = state.range_g, state.last_good, state.jump_g
        return state.pending is None and last is not None \
            and abs(x) <= r and abs(y) <= r and abs(z) <= r \
            and abs(x - last[0]) <= j and abs(y - last[1]) <= j and abs(z - last[2]) <= j

    @staticmethod
    def feed(state: _SensorState, v: tuple[float, float, float], stats: SpikeStats,
             index: int) -> list[tuple[float, float, float]]:
        """Push one sample; return the samples (0, 1 or 2) that are now final."""
        if SpikeFilter.normal(state, *v):
            state.last_good = v
            return [v]
        r = state.range_g
        if not (abs(v[0]) <= r and abs(v[1]) <= r and abs(v[2]) <= r):  # also catches NaN
            stats.out_of_range[index] += 1
            if state.pending is not None:  # the suspect's successor is garbage: keep the suspect
                suspect, state.pending = state.pending, None
                state.last_good = suspect
                return [suspect]
            return [] if state.last_good is None else [state.last_good]
        before = state.last_good
        if state.pending is not None:
            suspect, state.pending = state.pending, None
            assert before is not None
            state.last_good = v
            if _jump(v, before) <= state.jump_g / 2:
                stats.isolated[index] += 1  # back where it was: the suspect was a lone spike
                mid = ((before[0] + v[0]) / 2, (before[1] + v[1]) / 2, (before[2] + v[2]) / 2)
                return [mid, v]
            return [suspect, v]  # a real step: keep both
        if before is not None and _jump(v, before) > state.jump_g:
            state.pending = v
            return []
        state.last_good = v
        return [v]


class SnapshotBuffer:
    """Thread-safe per-sensor accumulator that yields one :class:`SensorFrame` per tick.

    Parameters
    ----------
    sensor_names : tuple of str
        Frame order of the sensors (default: the sensor layout's).
    kinds : sequence of {"remote", "nunchuk"}, optional
        Device of each sensor (sets its range and spike threshold); default: the kind the
        sensor layout gives each name (:meth:`of_layout` takes both from a layout).
    ranges_g, jumps_g : sequence of float, optional
        Override the physical range / spike jump per sensor.
    """

    def __init__(self, sensor_names: tuple[str, ...] = DEFAULT_LAYOUT.names,
                 ranges_g: tuple[float, ...] | None = None, *,
                 kinds: tuple[str, ...] | None = None,
                 jumps_g: tuple[float, ...] | None = None) -> None:
        self.sensor_names = tuple(sensor_names)
        n = len(self.sensor_names)
        if kinds is None:
            kinds = DEFAULT_LAYOUT.kinds_of(self.sensor_names)
        if len(kinds) != n:
            raise ValueError(f"expected {n} kinds, got {len(kinds)}")
        self.kinds = tuple(kinds)
        if ranges_g is None:
            ranges_g = tuple(REMOTE_RANGE_G if k == "remote" else NUNCHUK_RANGE_G for k in kinds)
        if jumps_g is None:
            jumps_g = tuple(REMOTE_JUMP_G if k == "remote" else NUNCHUK_JUMP_G for k in kinds)
        if len(ranges_g) != n or len(jumps_g) != n:
            raise ValueError(f"expected {n} ranges, got {len(ranges_g)}")
        self._states = [_SensorState(range_g=float(r), jump_g=float(j))
                        for r, j in zip(ranges_g, jumps_g)]
        self._lock = threading.Lock()
        self.spikes = SpikeStats(np.zeros(n, np.int64), np.zeros(n, np.int64))
        self.n_ticks = 0
        self._newest_t: float | None = None  # arrival of the newest sample this period

    @classmethod
    def of_layout(cls, layout: SensorLayout) -> SnapshotBuffer:
        """A buffer for the frames of ``layout``: its sensor order and device kinds."""
        return cls(layout.names, kinds=layout.kinds)

    @property
    def n_sensors(self) -> int:
        return len(self._states)

    def index(self, name: str) -> int:
        """Position of a sensor in the frame."""
        return self.sensor_names.index(name)

    def add(self, sensor: int, t: float, accel_g: tuple[float, float, float] | NDArray[np.float64]
            ) -> None:
        """Add one calibrated sample of ``sensor`` that arrived at ``t`` (seconds)."""
        x, y, z = float(accel_g[0]), float(accel_g[1]), float(accel_g[2])
        with self._lock:
            st = self._states[sensor]
            st.connected = True
            v = (x, y, z)
            if SpikeFilter.normal(st, x, y, z):  # feed's common case, without its list
                st.last_good = v
                st.accumulate(v)
            else:
                final = SpikeFilter.feed(st, v, self.spikes, sensor)
                for s in final:
                    st.accumulate(s)
                if not final:
                    return
            if self._newest_t is None or t > self._newest_t:
                self._newest_t = t

    def set_buttons(self, sensor: int, mask: int) -> None:
        """Record the buttons now held on ``sensor``'s device half."""
        with self._lock:
            self._states[sensor].buttons = int(mask)

    def set_connected(self, sensor: int, connected: bool) -> None:
        """Mark a sensor present or absent (controller lost, Nunchuk unplugged)."""
        with self._lock:
            st = self._states[sensor]
            st.connected = connected
            if not connected:
                st.pending = None
                st.buttons = 0

    def take(self, t: float) -> SensorFrame:
        """Snapshot all sensors at tick time ``t`` and start the next period."""
        accel, fresh, since, conn, counts, buttons = [], [], [], [], [], []
        with self._lock:  # plain lists, one array each at the end: this runs every tick
            for st in self._states:
                n_i = st.acc_n
                if n_i:
                    st.held = (st.sx / n_i, st.sy / n_i, st.sz / n_i)
                    st.sx = st.sy = st.sz = 0.0
                    st.acc_n = 0
                    st.ticks_since_fresh = 0
                else:
                    st.ticks_since_fresh = min(st.ticks_since_fresh + 1, 1 << 30)
                accel.append(st.held)
                fresh.append(n_i > 0)
                counts.append(n_i)
                since.append(st.ticks_since_fresh)
                conn.append(st.connected)
                buttons.append(st.buttons)
            self.n_ticks += 1
            newest, self._newest_t = self._newest_t, None
        return SensorFrame(t=t, accel_g=np.array(accel, dtype=np.float64).reshape(-1, 3),
                           fresh=np.array(fresh, dtype=bool),
                           ticks_since_fresh=np.array(since, dtype=np.int64),
                           connected=np.array(conn, dtype=bool),
                           n_samples=np.array(counts, dtype=np.int64), t_newest=newest,
                           buttons=np.array(buttons, dtype=np.int64))
