"""Capture benchmark: decode throughput, per-frame cost, live tick jitter (tools/bench-capture).

Not a test: it prints numbers for a human. Decode figures come from the committed fixture's
reports; the jitter run uses 4 simulated Wii Remotes + Nunchuks at 100 Hz on the real clock with
one reader thread each (LiveCapture), exactly as the daemon runs real controllers.
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

from wiimocapd.capture import sources
from wiimocapd.capture.pipeline import LiveCapture
from wiimocapd.capture.snapshot import SnapshotBuffer
from wiimocapd.logs import configure_logging
from wiimocapd.transports.base import MonotonicClock
from wiimocapd.transports.recording import read_recording
from wiimocapd.wiimote.reports import parse_input
from wiimocapd.wiimote.session import WiimoteSession

FIXTURE = Path(__file__).resolve().parents[1] / "fixtures" / "sim-4x-swing.hid"


def _rate(fn, n_items: int, min_s: float) -> tuple[float, float]:
    """Items per second of ``fn()`` (which handles ``n_items``), repeated for ``min_s``."""
    fn()  # warm-up
    reps, t0 = 0, time.perf_counter()
    while True:
        fn()
        reps += 1
        dt = time.perf_counter() - t0
        if dt >= min_s:
            return reps * n_items / dt, dt / (reps * n_items)


def bench_decode(min_s: float) -> list[tuple[str, str, str]]:
    rec = read_recording(FIXTURE)
    data = [e.data for e in rec.events if e.data[0] == 0x35]
    rows = []
    per_s, each = _rate(lambda: [parse_input(d) for d in data], len(data), min_s)
    rows.append(("parse_input (0x35)", f"{per_s:,.0f} reports/s", f"{each * 1e6:.2f} µs/report"))

    dev0 = [e for e in rec.events if e.device == 0]
    session = WiimoteSession(0)
    session.start(0.0)
    for e in dev0:  # bring it up with the recorded handshake: now streaming 0x35
        session.poll(e.t)
        session.receive(e.data, e.t)
    session.outgoing()
    assert session.state.value == "streaming", session.state
    t = [dev0[-1].t]
    reports = [e.data for e in dev0 if e.data[0] == 0x35]

    def feed() -> None:
        for d in reports:
            t[0] += 0.01
            session.receive(d, t[0])

    per_s, each = _rate(feed, len(reports), min_s)
    rows.append(("WiimoteSession.receive (0x35, 2 samples)", f"{per_s:,.0f} reports/s",
                 f"{each * 1e6:.2f} µs/report"))

    buf = SnapshotBuffer()
    sample = np.array([0.1, 0.2, 0.9])

    def add_take() -> None:  # one 60 Hz period's worth: ~13 samples over 8 sensors, one take
        for k in range(13):
            buf.add(k % 8, 0.0, sample)
        buf.take(0.0)

    per_s, each = _rate(add_take, 1, min_s)
    rows.append(("SnapshotBuffer 13 add + take", f"{per_s:,.0f} frames/s",
                 f"{each * 1e6:.1f} µs/frame"))

    def replay() -> None:
        for _ in sources.capture_recording(rec):
            pass

    n_frames = sum(1 for _ in sources.capture_recording(rec))
    per_s, each = _rate(replay, n_frames, min_s)
    rows.append((f"replay pipeline, fixture ({n_frames} frames, 4 ctl)",
                 f"{per_s:,.0f} frames/s", f"{each * 1e6:.1f} µs/frame"))
    return rows


def bench_live(seconds: float) -> tuple[list[tuple[str, str, str]], dict[str, float]]:
    clock = MonotonicClock()
    buffer = SnapshotBuffer()
    sims = sources.simulated_controllers(4, clock=clock, profile="realistic", rate_hz=100.0)
    links = sources.simulated_links(sims, buffer)
    live = LiveCapture(links, buffer, clock=clock)
    cpu0, wall0 = time.process_time(), time.perf_counter()
    frames = 0
    fresh = 0
    try:
        for f in live.frames(seconds):
            frames += 1
            fresh += int(f.fresh.sum())
    finally:
        live.stop()
    wall = time.perf_counter() - wall0
    cpu = time.process_time() - cpu0
    late_ms = np.array(live.tick_lateness_s) * 1000
    reports = sum(lk.stats.reports for lk in links)
    rows = [
        ("ticks (expected)", f"{frames} ({int(round(seconds * 60))})", ""),
        ("tick lateness p50", f"{np.percentile(late_ms, 50):.3f} ms", ""),
        ("tick lateness p99", f"{np.percentile(late_ms, 99):.3f} ms", ""),
        ("tick lateness max", f"{late_ms.max():.3f} ms", ""),
        ("ticks later than 1 ms / half a period",
         f"{int((late_ms > 1).sum())} / {int((late_ms > 1000 / 120).sum())}", ""),
        ("reports handled", f"{reports / wall:,.0f} reports/s", f"{reports} total"),
        ("fresh sensors per frame", f"{fresh / max(frames, 1):.2f} of 8", ""),
        ("CPU (4 reader threads + tick loop + simulators)", f"{100 * cpu / wall:.1f} % of a core",
         f"{cpu / max(frames, 1) * 1e3:.3f} ms CPU/frame"),
    ]
    return rows, {"p50": float(np.percentile(late_ms, 50)),
                  "p99": float(np.percentile(late_ms, 99))}


def _table(title: str, rows: list[tuple[str, str, str]]) -> None:
    w0 = max(len(r[0]) for r in rows)
    w1 = max(len(r[1]) for r in rows)
    print(f"\n{title}")
    print("-" * (w0 + w1 + 24))
    for a, b, c in rows:
        print(f"{a:<{w0}}  {b:>{w1}}  {c}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=15.0,
                        help="length of the live jitter run (default 15 s)")
    parser.add_argument("--decode-seconds", type=float, default=1.0,
                        help="minimum time per decode measurement (default 1 s)")
    parser.add_argument("--skip-live", action="store_true", help="decode figures only")
    args = parser.parse_args(argv)
    configure_logging(level="warning")
    print(f"wiimocapd capture benchmark  python {platform.python_version()}  "
          f"{platform.machine()}  {os.cpu_count()} CPUs  {platform.platform()}")
    _table("Decode and per-frame cost (single thread)", bench_decode(args.decode_seconds))
    if not args.skip_live:
        rows, _ = bench_live(args.seconds)
        _table(f"Live capture: 4 simulated controllers at 100 Hz, real clock, {args.seconds:g} s, "
               "60 Hz ticks (lateness = wake-up time minus schedule)", rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
