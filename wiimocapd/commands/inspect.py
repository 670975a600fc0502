"""Summarise a hid-recorder file: per device its ids, calibration, extension, rates, accel stats.

The calibration is not guessed from the bytes: each device's recorded reports are run through
the real driver session (:class:`~wiimocapd.wiimote.session.WiimoteSession`) at their recorded
times, so ``inspect`` shows exactly what ``capture --replay`` will use. Reports the session cannot
use (short, error codes) are counted, not fatal, and so are foreign replies (answers to requests
of another master such as hid-wiimote, or late duplicates); a malformed file is fatal.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..transports.recording import RecordedDevice, Recording, read_recording
from ..wiimote import session as ses
from ..wiimote.calibration import AccelCalibration

DATA_REPORT_MIN_ID = 0x30  # 0x30..0x3f are data reports; below are replies and status
_BLOCK = {"eeprom_0x16": "0x16", "eeprom_0x20": "0x20 (backup)", "nunchuk": "0xA40020",
          "default": "default"}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Flags of ``wiimocapd inspect``."""
    parser.add_argument("file", metavar="FILE.hid", help="hid-recorder file to summarise")
    parser.add_argument("--json", action="store_true", help="machine-readable output")


@dataclass
class _Samples:
    """Calibrated samples of one sensor, for the statistics."""

    values: list[tuple[float, float, float]] = field(default_factory=list)

    def summary(self) -> dict[str, Any] | None:
        if not self.values:
            return None
        a = np.asarray(self.values)
        return {"n": len(a), "mean": _r(a.mean(0)), "std": _r(a.std(0)), "min": _r(a.min(0)),
                "max": _r(a.max(0))}


def _r(v: np.ndarray, nd: int = 4) -> list[float]:
    return [round(float(x), nd) for x in v]


def _calibration(cal: AccelCalibration | None) -> dict[str, Any] | None:
    if cal is None:
        return None
    return {"zero": list(cal.zero), "one_g": list(cal.one_g), "block": _BLOCK[cal.source],
            "source": cal.source, "checksum_ok": cal.checksum_ok}


def inspect_device(recording: Recording, dev: RecordedDevice) -> dict[str, Any]:
    """Everything ``inspect`` reports about one device, as a JSON-ready dict."""
    info = dev.info
    events = list(recording.events_of(dev.index))
    out: dict[str, Any] = {
        "index": dev.index, "name": info.name, "bus": info.bus,
        "vendor_id": f"{info.vendor_id:04x}", "product_id": f"{info.product_id:04x}",
        "address": info.serial or None, "phys": dev.phys or None, "n_reports": len(events),
    }
    by_id: dict[int, int] = {}
    for e in events:
        by_id[e.data[0]] = by_id.get(e.data[0], 0) + 1
    out["reports_by_id"] = {f"0x{k:02x}": v for k, v in sorted(by_id.items())}
    times = [e.t for e in events]
    data_times = [e.t for e in events if e.data[0] >= DATA_REPORT_MIN_ID]
    out["duration_s"] = round(times[-1] - times[0], 6) if times else 0.0
    span = data_times[-1] - data_times[0] if len(data_times) > 1 else 0.0
    out["data_rate_hz"] = round((len(data_times) - 1) / span, 2) if span > 0 else 0.0
    gaps = np.diff(times) if len(times) > 1 else np.zeros(0)
    out["longest_gap_ms"] = round(float(gaps.max()) * 1000, 3) if gaps.size else 0.0
    out["longest_gap_at_s"] = round(times[int(gaps.argmax())], 6) if gaps.size else None

    try:
        session = ses.WiimoteSession(0, product_id=info.product_id, name=info.name,
                                     reconnect_after_s=math.inf)
    except ValueError as err:  # a non-Wii-Remote device in the file: ids only
        out["error"] = str(err)
        return out
    samples = {"remote": _Samples(), "nunchuk": _Samples()}
    reply_errors: dict[str, int] = {}
    session.start(times[0] if times else 0.0)
    for e in events:
        session.poll(e.t)
        for ev in session.receive(e.data, e.t):
            if isinstance(ev, ses.AccelSample):
                samples[ev.sensor].values.append(ev.accel_g)
            elif isinstance(ev, ses.ReplyError):
                reply_errors[ev.reason] = reply_errors.get(ev.reason, 0) + 1
        session.outgoing()  # a recording cannot be answered: drop what the session would send
    st = session.stats
    out["state"] = session.state.value
    out["extension"] = session.extension.value
    out["mode"] = f"0x{int(session.mode):02x}" if session.mode is not None else None
    out["calibration"] = {"remote": _calibration(session.calibration),
                          "nunchuk": _calibration(session.nunchuk_calibration)}
    out["accel_g"] = {k: v.summary() for k, v in samples.items()}
    out["unusable"] = {k: st.unusable.get(k, 0) for k in
                       ("short", "unknown_id", "malformed", "error_code", "bad_calibration")}
    out["foreign_replies"] = sum(st.foreign.values())
    out["reply_errors"] = reply_errors
    out["timeouts"], out["retries"] = st.timeouts, st.retries
    return out


def inspect_recording(recording: Recording) -> dict[str, Any]:
    """The whole report: file, comments count, and one entry per device."""
    return {"path": recording.path, "n_devices": len(recording.devices),
            "n_events": len(recording.events),
            "devices": [inspect_device(recording, d) for d in recording.devices]}


def _fmt3(v: list[Any] | None, width: int = 7, nd: int = 3) -> str:
    if v is None:
        return "-"
    return " ".join(f"{x:+{width}.{nd}f}" if isinstance(x, float) else f"{x:>4}" for x in v)


def format_text(report: dict[str, Any]) -> str:
    """Human-readable form of :func:`inspect_recording`."""
    lines = [f"{report['path']}: {report['n_devices']} device(s), {report['n_events']} reports"]
    for d in report["devices"]:
        lines.append("")
        lines.append(f"device {d['index']}: {d['name']}  bus {d['bus']:#06x} "
                     f"vid {d['vendor_id']} pid {d['product_id']}  address {d['address'] or '?'}")
        if "error" in d:
            lines.append(f"  not analysed: {d['error']}")
        lines.append(f"  reports {d['n_reports']} over {d['duration_s']:.2f} s: "
                     + ", ".join(f"{k} x{v}" for k, v in d["reports_by_id"].items()))
        lines.append(f"  data rate {d['data_rate_hz']:.1f} Hz, longest gap "
                     f"{d['longest_gap_ms']:.1f} ms")
        if "error" in d:
            continue
        lines.append(f"  state {d['state']}, mode {d['mode'] or '-'}, extension {d['extension']}")
        for sensor, cal in d["calibration"].items():
            if cal is None:
                lines.append(f"  {sensor:8s} calibration: none")
            else:
                lines.append(f"  {sensor:8s} calibration: zero {_fmt3(cal['zero'])}  1 g "
                             f"{_fmt3(cal['one_g'])}  block {cal['block']}, checksum "
                             f"{'ok' if cal['checksum_ok'] else 'BAD'}")
        for sensor, s in d["accel_g"].items():
            if s is None:
                lines.append(f"  {sensor:8s} accel: no samples")
                continue
            lines.append(f"  {sensor:8s} accel g ({s['n']} samples)   x       y       z")
            for stat in ("mean", "std", "min", "max"):
                lines.append(f"    {stat:4s}                      {_fmt3(s[stat])}")
        bad = {k: v for k, v in d["unusable"].items() if v}
        lines.append("  unusable replies: " + (", ".join(f"{k} {v}" for k, v in bad.items())
                                               or "none")
                     + f"; foreign replies {d['foreign_replies']}; timeouts {d['timeouts']}, "
                       f"retries {d['retries']}")
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    """Print the summary; RecordingError (file:line) is mapped to exit 1 by the CLI."""
    report = inspect_recording(read_recording(args.file))
    if args.json:
        sys.stdout.write(json.dumps(report, indent=2) + "\n")
    else:
        sys.stdout.write(format_text(report) + "\n")
    return 0
