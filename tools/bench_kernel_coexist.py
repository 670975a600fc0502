"""Capture beside the kernel's hid-wiimote: freshness, stale stretches, Nunchuk drops (a bench).

Not a test: it runs what a user runs, ``wiimocapd capture --simulate --kernel hid-wiimote --fast
--seconds N --jsonl`` (4 simulated remotes + Nunchuks on virtual time, the simulated kernel
driver bound to each), reads the JSON frames it prints and its log, and prints per sensor, after
the bring-up: the share of frames with a fresh sample, the longest stale stretch, and how often a
sensor went from connected to not (a dropped Nunchuk shows there, and as an extension change in
the log). Issue 18's acceptance: realistic link every sensor fresh in >= 97 % of frames, no
stretch over 1 s, no Nunchuk dropped; harsh link every Nunchuk kept.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path

from wiimocapd.capture.health import StreamHealth, stream_health
from wiimocapd.layout import DEFAULT_LAYOUT

ROOT = Path(__file__).resolve().parents[1]
MIN_FRESH = 0.97
SENSORS = DEFAULT_LAYOUT.names  # capture's order without a config file (--simulate)


def run_capture(seconds: float, profile: str, kernel: str
                ) -> tuple[StreamHealth, Counter[int], float]:
    """One ``capture`` run: its stream health and extension changes per slot after the first."""
    cmd = [sys.executable, "-m", "wiimocapd", "--log-json", "capture", "--simulate", "--fast",
           "--jsonl", "--seconds", f"{seconds:g}", "--profile", profile, "--kernel", kernel]
    print(f"$ wiimocapd {' '.join(cmd[4:])}", file=sys.stderr)
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    assert proc.stdout is not None and proc.stderr is not None
    fresh, connected = [], []
    expected = int(seconds * 60)
    for n, line in enumerate(proc.stdout, start=1):
        frame = json.loads(line)
        fresh.append(frame["fresh"])
        connected.append(frame["connected"])
        if n % max(1, expected // 10) == 0:
            print(f"  {100 * n / expected:5.1f} %  ({n} frames, {time.perf_counter() - t0:.0f} s)",
                  file=sys.stderr)
    log = proc.stderr.read()
    if proc.wait() != 0:
        raise SystemExit(f"capture failed:\n{log[-2000:]}")
    changes: Counter[int] = Counter()
    for raw in log.splitlines():
        text = raw[raw.find("{"):]
        if '"extension_changed"' not in text:
            continue
        try:
            changes[json.loads(text).get("slot", -1)] += 1
        except ValueError:
            continue
    drops = Counter({slot: n - 1 for slot, n in changes.items() if n > 1})  # first = bring-up
    return stream_health(fresh, connected), drops, time.perf_counter() - t0


def report(title: str, health: StreamHealth, ext_drops: Counter[int], wall_s: float,
           acceptance: str | None) -> bool:
    """Print one run; ``acceptance``: "all" (issue 18's realistic-link figures), "nunchuks"
    (every Nunchuk kept) or None (a reference run). Returns whether it holds."""
    print(f"\n{title}  ({health.n_frames} frames after a {health.start}-frame bring-up, "
          f"{wall_s:.0f} s wall)")
    print(f"{'sensor':<11} {'fresh %':>8} {'max stale s':>12} {'drops':>6}")
    for name, f, s, d in zip(SENSORS, health.fresh_fraction, health.max_stale_s, health.drops,
                             strict=True):
        print(f"{name:<11} {100 * f:8.2f} {s:12.3f} {d:6d}")
    nunchuk_drops = sum(health.drops[1::2]) + sum(ext_drops.values())
    print(f"worst fresh {100 * health.worst_fresh_fraction:.2f} %, longest stale "
          f"{health.worst_stale_s:.3f} s, Nunchuk drops {nunchuk_drops} "
          f"(extension changes after bring-up: {dict(ext_drops) or 0})")
    if acceptance is None:
        return True
    ok = nunchuk_drops == 0 and health.n_frames > 0
    if acceptance == "all":
        ok = ok and health.worst_stale_s <= 1.0 and health.worst_fresh_fraction >= MIN_FRESH
        wants = (f"every sensor fresh in >= {100 * MIN_FRESH:.0f} % of frames, no stale stretch"
                 " > 1 s, no Nunchuk dropped")
    else:
        wants = "every Nunchuk kept"
    print(f"acceptance ({wants}): {'PASS' if ok else 'FAIL'}")
    return ok


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=600.0,
                        help="capture time of each run (default 600 s, as issue 18 asks)")
    parser.add_argument("--baseline", action="store_true",
                        help="also run the realistic link without the kernel driver")
    args = parser.parse_args(argv)
    print(f"wiimocapd beside hid-wiimote  python {platform.python_version()}  "
          f"{platform.machine()}  {os.cpu_count()} CPUs")
    ok = True
    runs: list[tuple[str, str, str | None]] = [("realistic", "hid-wiimote", "all"),
                                               ("harsh", "hid-wiimote", "nunchuks")]
    if args.baseline:
        runs.insert(0, ("realistic", "none", None))
    for profile, kernel, acceptance in runs:
        health, drops, wall = run_capture(args.seconds, profile, kernel)
        ok &= report(f"{profile} link, kernel driver: {kernel}, {args.seconds:g} s", health,
                     drops, wall, acceptance)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
