"""Stream 60 Hz sensor frames: live from the controllers, from a recording, or simulated.

With ``--jsonl`` every frame is one JSON object on stdout (``t`` in seconds of recording time,
``accel_g`` as 8 lists of 3 floats in configured sensor order, ``fresh``, ``ticks_since_fresh``,
``connected``); without it a status line per ~0.1 s (or per frame with ``--every-frame``).
A replay runs the mounting calibration its recording holds (A+B held, the still poses) and
prints the frames as the daemon's model gets them, rotated from where it took effect.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from collections.abc import Iterator, Sequence
from typing import TextIO

import structlog

from ..capture import sources
from ..capture.link import ControllerLink
from ..capture.pipeline import LiveCapture
from ..capture.snapshot import SensorFrame, SnapshotBuffer
from ..config import Config, load_config
from ..errors import WiimocapError
from ..stages import build_stages, link_controllers
from ..transports.base import MonotonicClock
from ..transports.link_profiles import LINK_PROFILE_NAMES

log = structlog.get_logger("wiimocapd.capture")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Flags of ``wiimocapd capture``."""
    src = parser.add_mutually_exclusive_group()
    src.add_argument("--replay", metavar="FILE.hid", help="replay a hid-recorder file")
    src.add_argument("--simulate", action="store_true",
                     help="four simulated Wii Remotes + Nunchuks (realistic link)")
    parser.add_argument("--fast", action="store_true",
                        help="as fast as possible (replay, or simulate on virtual time)")
    parser.add_argument("--seconds", type=float, default=None, metavar="N",
                        help="stop after N seconds of capture time")
    parser.add_argument("--jsonl", action="store_true", help="one JSON object per frame")
    parser.add_argument("--every-frame", action="store_true",
                        help="a human line per frame instead of ~10 per second")
    parser.add_argument("--profile", default="realistic", choices=LINK_PROFILE_NAMES,
                        help="link profile of --simulate (default: realistic)")
    parser.add_argument("--kernel", default="none", choices=sources.KERNEL_DRIVERS,
                        help="with --simulate: the kernel driver bound to each remote "
                             "(hid-wiimote: its own requests and mode changes, as on a stock "
                             "kernel; default: none)")
    parser.add_argument("--config", metavar="FILE", help="config file (default: /etc/wiimocapd)")


def _kernel(args: argparse.Namespace) -> str | None:
    """``--kernel``, which only a simulation can choose (live, the system decides)."""
    if args.kernel != "none" and not args.simulate:
        raise WiimocapError("--kernel needs --simulate (live remotes have the driver the system "
                            "binds; wiimocapd logs it as controller_driver)")
    return None if args.kernel == "none" else args.kernel


def _config(args: argparse.Namespace) -> Config:
    if args.config is None and (args.replay or args.simulate):
        return sources.default_config()  # offline sources do not depend on the host's config
    return load_config(args.config)


def _frames(args: argparse.Namespace, config: Config
            ) -> tuple[Iterator[SensorFrame], list[ControllerLink], float, LiveCapture | None]:
    """The frame source, its links, the time origin of ``t`` and the live capture to stop."""
    if args.replay:
        run = sources.replay_run(args.replay, fast=args.fast, config=config)
        return run.frames, run.links, 0.0, None
    if args.simulate and args.fast:
        run = sources.simulated_run(args.seconds if args.seconds is not None else 10.0,
                                    config=config, profile=args.profile,
                                    kernel=_kernel(args))
        return run.frames, run.links, 0.0, None
    buffer = SnapshotBuffer.of_layout(config.controllers.layout)
    clock = MonotonicClock()
    if args.simulate:
        sims = sources.simulated_controllers(4, clock=clock, profile=args.profile,
                                             kernel=_kernel(args))
        links = sources.simulated_links(sims, buffer, config=config)
    else:
        links = sources.live_links(config, buffer)
        if sources.open_now(links) == 0:
            log.warning("no_controller_found",
                        hint="pair with the red sync button; waiting for controllers")
    live = LiveCapture(links, buffer, rate_hz=config.capture.rate_hz, clock=clock,
                       scan_interval_s=config.capture.scan_interval_s)
    t0 = clock.now()
    return live.frames(args.seconds), links, t0, live


def _human_line(frame: SensorFrame, t: float, names: Sequence[str],
                links: Sequence[ControllerLink]) -> str:
    """``t=  1.23  forearm_l +0.01 -0.02 +1.00* ...`` (``*`` fresh, ``-`` absent)."""
    parts = [f"t={t:8.3f}"]
    for name, a, fresh, conn in zip(names, frame.accel_g, frame.fresh, frame.connected,
                                    strict=True):
        mark = "*" if fresh else ("-" if not conn else " ")
        parts.append(f"{name} {a[0]:+.2f} {a[1]:+.2f} {a[2]:+.2f}{mark}")
    states = " ".join(f"{lk.slot}:{lk.stats.state[:6]}" for lk in links)
    return "  ".join(parts) + f"  [{states}]"


def _emit(out: TextIO, text: str) -> None:
    out.write(text + "\n")


def run(args: argparse.Namespace) -> int:
    """Stream frames until the source ends, ``--seconds`` pass, or Ctrl-C."""
    config = _config(args)
    if args.fast and not (args.replay or args.simulate):
        raise WiimocapError("--fast needs --replay or --simulate")
    _kernel(args)
    frames, links, t0, live = _frames(args, config)
    names = config.controllers.sensor_names
    # the frames as the daemon's model would get them (in the configured order)
    # no control socket here: `wiimocapd calibrate` is for the daemon
    quiet = dataclasses.replace(config, control=dataclasses.replace(config.control,
                                                                    enabled=False))
    stages = build_stages(quiet, names, live=not args.replay,
                          controllers=link_controllers(links))
    out = sys.stdout
    period = 1.0 / config.capture.rate_hz
    n = 0
    try:
        for frame in map(stages.process, frames):
            t = frame.t - t0
            if args.seconds is not None and t > args.seconds + 1e-9:
                break
            n += 1
            if args.jsonl:
                line = frame.to_json()
                line["t"] = round(t, 6)
                _emit(out, json.dumps(line, separators=(",", ":")))
            elif args.every_frame or n % max(1, round(0.1 / period)) == 0:
                _emit(out, _human_line(frame, t, names, links))
        out.flush()
    except BrokenPipeError:
        # the reader went away (``| head``): stop quietly, and keep Python's exit-time flush of
        # the dead stdout from printing a second error
        _silence_stdout()
    except KeyboardInterrupt:
        pass
    finally:
        if live is not None:
            live.stop()
        stages.close()
    return 0


def _silence_stdout() -> None:
    import os

    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError):  # stdout is not a real file (capsys): nothing to silence
        pass
