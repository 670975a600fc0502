"""How well a stream of frames kept each sensor: fresh share, longest stale stretch, drops.

Pure numpy over the ``fresh`` / ``connected`` flags of :class:`~.snapshot.SensorFrame` (or their
JSON lines), counted from the end of the bring-up: the first frame by which every sensor has been
fresh at least once. Used by ``tools/bench-kernel-coexist`` and the tests that hold the simulated
rig to the figures a user gets.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

__all__ = ["StreamHealth", "stream_health"]


@dataclass(frozen=True)
class StreamHealth:
    """Per sensor, after the bring-up (``start`` = its first frame)."""

    start: int
    n_frames: int
    fresh_fraction: tuple[float, ...]
    max_stale_s: tuple[float, ...]  # longest run of frames without a fresh sample
    drops: tuple[int, ...]  # times the sensor went from connected to not connected

    @property
    def worst_fresh_fraction(self) -> float:
        return min(self.fresh_fraction) if self.fresh_fraction else 0.0

    @property
    def worst_stale_s(self) -> float:
        return max(self.max_stale_s) if self.max_stale_s else 0.0


def _longest_false_run(col: np.ndarray) -> int:
    if col.all():
        return 0
    # lengths of runs of False: positions of True bound them
    edges = np.flatnonzero(np.diff(np.concatenate(([True], col, [True])).astype(np.int8)))
    starts, ends = edges[0::2], edges[1::2]
    return int((ends - starts).max()) if len(starts) else 0


def stream_health(fresh: ArrayLike, connected: ArrayLike, rate_hz: float = 60.0) -> StreamHealth:
    """Figures of a run; ``fresh``, ``connected``: shape (n_frames, n_sensors) booleans.

    A run in which some sensor is never fresh has no end of bring-up: ``start`` is then
    ``n_frames`` and every figure is empty.
    """
    f = np.asarray(fresh, dtype=bool)
    c = np.asarray(connected, dtype=bool)
    if f.ndim != 2 or f.shape != c.shape:
        raise ValueError(f"fresh and connected must be (n_frames, n_sensors), got {f.shape} "
                         f"and {c.shape}")
    n, k = f.shape
    seen = np.logical_or.accumulate(f, axis=0).all(axis=1) if n else np.zeros(0, bool)
    if not seen.any():
        return StreamHealth(n, 0, (), (), ())
    start = int(np.argmax(seen))
    f, c = f[start:], c[start:]
    fractions = tuple(float(x) for x in f.mean(axis=0))
    stale = tuple(_longest_false_run(f[:, j]) / rate_hz for j in range(k))
    drops = tuple(int(((c[:-1, j]) & ~c[1:, j]).sum()) for j in range(k))
    return StreamHealth(start, len(f), fractions, stale, drops)
