"""Align a recording with its mocap take by the fist strikes (paper section 4.2).

Prints the offset (recording time minus mocap time, in frames and seconds), the drift between
the start and end strikes, and a confidence in [0, 1]. Exits with an error when no strike is found.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--bvh", required=True, metavar="TAKE.bvh", help="the mocap take")
    p.add_argument("--hid", required=True, metavar="TAKE.hid", help="the sensor recording")
    p.add_argument("--json", action="store_true", help="print JSON")


def run(args: argparse.Namespace) -> int:
    from ..synthesis.sync_take import sync_recording
    from ..synthesis.takes import load_take

    take = load_take(args.bvh)
    result, _ = sync_recording(take, Path(args.hid))
    if args.json:
        print(json.dumps(result.to_json()))
    else:
        print(f"offset     {result.offset_s:+.4f} s  ({result.offset_frames:+d} frames at "
              f"{result.rate_hz:g} Hz; recording time = mocap time + offset)")
        print(f"drift      {result.drift_s:+.4f} s  (end strike vs start strike)")
        print(f"confidence {result.confidence:.2f}")
        print("strikes    mocap " + ", ".join(f"{t:.3f}" for t in result.mocap_strikes_s)
              + " s; recording " + ", ".join(f"{t:.3f}" for t in result.sensor_strikes_s) + " s")
    return 0
