"""What the daemon measures about itself, in fixed memory (a service runs for months)."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np


class Histogram:
    """Counts of durations in fixed log-spaced bins (1 µs .. 100 s, 2.3 % apart): percentiles
    of a whole run in constant memory (HdrHistogram's idea). A percentile is the geometric
    middle of its bin, within 1.2 % of the value; values outside the range land in the end bins."""

    LO_S: float = 1e-6
    DECADES: int = 8
    PER_DECADE: int = 100

    def __init__(self) -> None:
        self.counts = [0] * (self.DECADES * self.PER_DECADE)  # a list: add() runs 3 times a tick
        self.n = 0
        self.max = 0.0

    def add(self, seconds: float) -> None:
        """Count one duration (negative and NaN count as the lowest bin)."""
        x = seconds / self.LO_S
        i = int(math.log10(x) * self.PER_DECADE) if x > 1.0 else 0
        self.counts[min(i, len(self.counts) - 1)] += 1
        self.n += 1
        self.max = max(self.max, seconds)

    def percentile(self, q: float) -> float | None:
        """The ``q``-th percentile in seconds (None when empty)."""
        if self.n == 0:
            return None
        rank = max(1, math.ceil(q / 100.0 * self.n))
        i = int(np.searchsorted(np.cumsum(np.asarray(self.counts, dtype=np.int64)), rank))
        return self.LO_S * 10.0 ** ((i + 0.5) / self.PER_DECADE)


@dataclass
class Metrics:
    """What the daemon measures about itself (``daemon_stats`` log line, sd_notify STATUS):
    percentiles over the whole run, in fixed memory (a service runs for months)."""

    frames: int = 0
    latency_s: Histogram = field(default_factory=Histogram)
    jitter_s: Histogram = field(default_factory=Histogram)
    """|tick interval - tick period|"""
    step_s: Histogram = field(default_factory=Histogram)
    reloads: int = 0
    time_jumps: int = 0
    started_mono: float = field(default_factory=time.monotonic)

    def summary(self) -> dict[str, Any]:
        """Percentiles in ms (None when nothing measured)."""

        def pct(h: Histogram, q: float) -> float | None:
            v = h.percentile(q)
            return None if v is None else round(v * 1000.0, 3)

        elapsed = time.monotonic() - self.started_mono
        return {
            "frames": self.frames,
            "pose_hz": round(self.frames / elapsed, 2) if elapsed > 0 else 0.0,
            "latency_p50_ms": pct(self.latency_s, 50), "latency_p99_ms": pct(self.latency_s, 99),
            "jitter_p50_ms": pct(self.jitter_s, 50), "jitter_p99_ms": pct(self.jitter_s, 99),
            "jitter_max_ms": round(self.jitter_s.max * 1000.0, 3),
            "step_p50_ms": pct(self.step_s, 50), "step_p99_ms": pct(self.step_s, 99),
            "reloads": self.reloads, "time_jumps": self.time_jumps,
        }
