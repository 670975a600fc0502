"""Record the connected controllers to a hid-recorder file.

The controllers are driven exactly as ``capture`` drives them (bring-up, calibration reads,
continuous 0x35), and every input report they send, handshake replies (0x20, 0x21, 0x22)
included, is written with its arrival time, relative to the start of the recording. Ctrl-C stops
cleanly: the file is flushed and stays valid.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import TextIO

import structlog

from ..capture import sources
from ..capture.link import ControllerLink
from ..capture.pipeline import LiveCapture
from ..capture.snapshot import SnapshotBuffer
from ..config import load_config
from ..errors import WiimocapError
from ..transports.base import MonotonicClock
from ..transports.link_profiles import LINK_PROFILE_NAMES
from ..transports.recording import RecordingWriter

log = structlog.get_logger("wiimocapd.record")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Flags of ``wiimocapd record``."""
    parser.add_argument("--out", required=True, metavar="FILE.hid", help="file to write")
    parser.add_argument("--seconds", type=float, default=None, metavar="N",
                        help="stop after N seconds (default: until Ctrl-C)")
    parser.add_argument("--simulate", action="store_true",
                        help="record four simulated controllers instead of real ones")
    parser.add_argument("--fast", action="store_true",
                        help="with --simulate: run on virtual time, as fast as possible")
    parser.add_argument("--profile", default="realistic", choices=LINK_PROFILE_NAMES,
                        help="link profile of --simulate (default: realistic)")
    parser.add_argument("--kernel", default="none", choices=sources.KERNEL_DRIVERS,
                        help="with --simulate: the kernel driver bound to each remote "
                             "(hid-wiimote: its replies are recorded too; default: none)")
    parser.add_argument("--config", metavar="FILE", help="config file (default: /etc/wiimocapd)")


def run(args: argparse.Namespace) -> int:
    """Record until ``--seconds`` or Ctrl-C; progress goes to stderr."""
    if args.fast and not args.simulate:
        raise WiimocapError("--fast needs --simulate (real controllers run in real time)")
    if args.fast and args.seconds is None:
        raise WiimocapError("--simulate --fast needs --seconds")
    if args.kernel != "none" and not args.simulate:
        raise WiimocapError("--kernel needs --simulate")
    kernel = None if args.kernel == "none" else args.kernel
    out_path = Path(args.out)
    try:
        fileobj = open(out_path, "w", encoding="utf-8", newline="\n")
    except OSError as err:
        raise WiimocapError(f"{out_path}: cannot write: {err.strerror or err}") from err
    what = "simulated" if args.simulate else "live"
    with fileobj:
        if args.fast:
            run_ = sources.write_simulated_recording(
                fileobj, args.seconds, profile=args.profile, kernel=kernel,
                description=f"wiimocapd record --simulate --fast ({args.profile} link"
                            + (f", {kernel} bound)" if kernel else ")"))
            n = sum(lk.stats.reports for lk in run_.links)
            log.info("recording_written", path=str(out_path), reports=n, seconds=args.seconds)
            return 0
        return _record_live(args, fileobj, out_path, what, kernel)


def _record_live(args: argparse.Namespace, fileobj: TextIO, out_path: Path, what: str,
                 kernel: str | None = None) -> int:
    """Real-time recording through LiveCapture (hidraw, or simulators on the real clock)."""
    config = sources.default_config() if args.simulate and args.config is None \
        else load_config(args.config)
    clock = MonotonicClock()
    buffer = SnapshotBuffer.of_layout(config.controllers.layout)
    t0 = clock.now()
    writer = RecordingWriter(fileobj, t0=t0,
                             description=f"wiimocapd record ({what} controllers)")
    recorder = sources.ReportRecorder(writer)
    if args.simulate:
        sims = sources.simulated_controllers(4, clock=clock, profile=args.profile,
                                             kernel=kernel)
        links = sources.simulated_links(sims, buffer, config=config, on_report=recorder)
    else:
        links = sources.live_links(config, buffer, on_report=recorder)
        if sources.open_now(links) == 0:
            log.warning("no_controller_found",
                        hint="pair with the red sync button; waiting for controllers")
    recorder.bind(links)
    live = LiveCapture(links, buffer, rate_hz=config.capture.rate_hz, clock=clock,
                       scan_interval_s=config.capture.scan_interval_s)
    interrupted = False
    last_progress = t0
    try:
        for frame in live.frames(args.seconds):
            if frame.t - last_progress >= 1.0:
                last_progress = frame.t
                _progress(frame.t - t0, recorder.n_events, links)
    except KeyboardInterrupt:
        interrupted = True
    finally:
        live.stop()
        writer.close()
    _progress(clock.now() - t0, recorder.n_events, links, end=True)
    log.info("recording_written", path=str(out_path), reports=recorder.n_events,
             devices=len(recorder.devices), interrupted=interrupted)
    return 0


def _progress(t: float, n_events: int, links: Sequence[ControllerLink], end: bool = False
              ) -> None:
    """One progress line on stderr (a terminal sees it rewritten in place)."""
    states = " ".join(f"{lk.slot}:{lk.stats.state}" for lk in links)
    line = f"recording {t:7.1f} s  {n_events:7d} reports  [{states}]"
    if sys.stderr.isatty():
        sys.stderr.write("\r" + line + ("\n" if end else ""))
    else:
        sys.stderr.write(line + "\n")
    sys.stderr.flush()

