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
    """Running statistics of one sensor's calibrated samples, in constant memory: samples are
    folded in chunks (Chan et al.'s pairwise update of mean and squared deviations)."""

    chunk: list[tuple[float, float, float]] = field(default_factory=list)
    n: int = 0
    mean: np.ndarray = field(default_factory=lambda: np.zeros(3))
    m2: np.ndarray = field(default_factory=lambda: np.zeros(3))
    lo: np.ndarray = field(default_factory=lambda: np.full(3, np.inf))
    hi: np.ndarray = field(default_factory=lambda: np.full(3, -np.inf))

    def add(self, v: tuple[float, float, float]) -> None:
        self.chunk.append(v)
        if len(self.chunk) >= 4096:
            self._fold()

    def _fold(self) -> None:
        if not self.chunk:
            return
        a = np.asarray(self.chunk, dtype=np.float64)
        self.chunk.clear()
        nb, mb = len(a), a.mean(0)
        m2b = ((a - mb) ** 2).sum(0)
        n = self.n + nb
        delta = mb - self.mean
        self.mean = self.mean + delta * (nb / n)
        self.m2 = self.m2 + m2b + delta ** 2 * (self.n * nb / n)
        self.n = n
        self.lo, self.hi = np.minimum(self.lo, a.min(0)), np.maximum(self.hi, a.max(0))

    def summary(self) -> dict[str, Any] | None:
        self._fold()
        if not self.n:
            return None
        return {"n": self.n, "mean": _r(self.mean), "std": _r(np.sqrt(self.m2 / self.n)),
                "min": _r(self.lo), "max": _r(self.hi)}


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
    out: dict[str, Any] = {
        "index": dev.index, "name": info.name, "bus": info.bus,
        "vendor_id": f"{info.vendor_id:04x}", "product_id": f"{info.product_id:04x}",
        "address": info.serial or None, "phys": dev.phys or None,
    }
    # one pass, constant memory: a recording may be an hour of reports
    by_id: dict[int, int] = {}
    n_reports = n_data = 0
    first = last = data_first = data_last = math.nan
    gap_max, gap_at = -1.0, math.nan
    for e in recording.events_of(dev.index):
        by_id[e.data[0]] = by_id.get(e.data[0], 0) + 1
        if n_reports:
            if e.t - last > gap_max:
                gap_max, gap_at = e.t - last, last
        else:
            first = e.t
        last = e.t
        n_reports += 1
        if e.data[0] >= DATA_REPORT_MIN_ID:
            data_first = e.t if not n_data else data_first
            data_last = e.t
            n_data += 1
    out["n_reports"] = n_reports
    out["reports_by_id"] = {f"0x{k:02x}": v for k, v in sorted(by_id.items())}
    out["duration_s"] = round(last - first, 6) if n_reports else 0.0
    span = data_last - data_first if n_data > 1 else 0.0
    out["data_rate_hz"] = round((n_data - 1) / span, 2) if span > 0 else 0.0
    out["longest_gap_ms"] = round(gap_max * 1000, 3) if n_reports > 1 else 0.0
    out["longest_gap_at_s"] = round(gap_at, 6) if n_reports > 1 else None

    try:
        session = ses.WiimoteSession(0, product_id=info.product_id, name=info.name,
                                     reconnect_after_s=math.inf)
    except ValueError as err:  # a non-Wii-Remote device in the file: ids only
        out["error"] = str(err)
        return out
    samples = {"remote": _Samples(), "nunchuk": _Samples()}
    reply_errors: dict[str, int] = {}
    session.start(first if n_reports else 0.0)
    for e in recording.events_of(dev.index):
        session.poll(e.t)
        for ev in session.receive(e.data, e.t):
            if isinstance(ev, ses.AccelSample):
                samples[ev.sensor].add(ev.accel_g)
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
