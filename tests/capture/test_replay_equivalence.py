"""A recording written while simulating replays to the same frames as the simulated run."""

from __future__ import annotations

import io

import numpy as np

from wiimocapd.capture import sources
from wiimocapd.transports.recording import parse_recording


def test_recorded_simulation_replays_to_the_same_frames() -> None:
    buf = io.StringIO()
    live = sources.write_simulated_recording(buf, 10.0, profile="harsh", seed=7, loss=0.05)
    # the live frames of that same run: the generator is exhausted, so run it again identically
    again = sources.simulated_run(10.0, profile="harsh", seed=7, loss=0.05)
    live_frames = list(again.frames)
    assert sum(lk.stats.reports for lk in live.links) == sum(
        lk.stats.reports for lk in again.links)

    recording = parse_recording(buf.getvalue().splitlines(), "sim.hid")
    assert len(recording.devices) == 4
    replayed = list(sources.capture_recording(recording))
    n = len(live_frames)
    assert n == 600 and len(replayed) >= n - 1  # the replay ends with the last report
    m = min(n, len(replayed))
    a = np.stack([f.accel_g for f in live_frames[:m]])
    b = np.stack([f.accel_g for f in replayed[:m]])
    np.testing.assert_allclose([f.t for f in replayed[:m]], [f.t for f in live_frames[:m]])
    # times are rounded to 1 µs in the file: a report within 1 µs of a tick may change sides
    differ = np.abs(a - b).max(axis=(1, 2)) > 1e-9
    assert differ.mean() <= 0.005
    for name in ("fresh", "connected"):
        x = np.stack([getattr(f, name) for f in live_frames[:m]])
        y = np.stack([getattr(f, name) for f in replayed[:m]])
        assert (x != y).any(axis=1).mean() <= 0.005
