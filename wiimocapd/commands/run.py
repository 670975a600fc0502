"""Run the daemon: capture (controllers, simulator or a recording), estimate poses, publish them.

Live controllers by default (hidraw, the slots of ``[[controllers.slot]]``); ``--simulate`` uses
four simulated Wii Remotes on the real clock; ``--replay FILE.hid`` replays a recording as it was
recorded (``--fast``: as fast as possible, ``--loop``: over and over, ``t`` keeps growing). The
config is ``/etc/wiimocapd/wiimocapd.toml`` unless ``--config`` names one (a missing default
file means built-in defaults); flags override it. The model is ``--model``, else the config's
``model.path``, else (``model.fallback_to_bundled``) the default model bundled in the package
(``wiimocapd/data/default-model.npz``, or ``$WIIMOCAPD_BUNDLED_MODEL``). SIGTERM stops, SIGHUP
reloads config and model.
"""

from __future__ import annotations

import argparse
from typing import Any

from ..daemon import SourceSpec, run_daemon
from ..errors import WiimocapError
from ..transports.link_profiles import LINK_PROFILE_NAMES


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Flags of ``wiimocapd run``."""
    parser.add_argument("--config", metavar="FILE",
                        help="TOML config (default /etc/wiimocapd/wiimocapd.toml if present)")
    src = parser.add_mutually_exclusive_group()
    src.add_argument("--replay", metavar="FILE.hid",
                     help="replay a hid-recorder file instead of live controllers")
    src.add_argument("--simulate", action="store_true",
                     help="four simulated Wii Remotes + Nunchuks on the real clock")
    parser.add_argument("--fast", action="store_true",
                        help="replay as fast as possible instead of as recorded")
    parser.add_argument("--loop", action="store_true", help="replay the recording again and again")
    parser.add_argument("--profile", default="realistic", choices=LINK_PROFILE_NAMES,
                        help="link error profile of --simulate (default: realistic)")
    parser.add_argument("--kernel", default="none", choices=("none", "hid-wiimote"),
                        help="with --simulate: the kernel driver bound to each remote "
                             "(default: none)")
    parser.add_argument("--model", metavar="FILE", help="pose model .npz (overrides model.path)")
    parser.add_argument("--pub", metavar="ENDPOINT", action="append", default=None,
                        help="bind here instead of publish.endpoints (repeatable), "
                             "e.g. tcp://127.0.0.1:5556 or ipc:///run/wiimocapd/pose.sock")
    parser.add_argument("--sndhwm", type=int, default=None, metavar="N",
                        help="messages queued per subscriber (overrides publish.sndhwm)")
    parser.add_argument("--seconds", type=float, default=None, metavar="N",
                        help="stop after N seconds of capture time (N * rate frames)")
    parser.add_argument("--wait-subscriber", type=float, default=0.0, metavar="S",
                        help="before the first frame, wait up to S seconds for a subscriber "
                             "(tests, demos: no message is lost to ZeroMQ's slow joiner)")
    parser.add_argument("--vmc", metavar="HOST:PORT", nargs="?", const="127.0.0.1:39539",
                        help="also send the VMC protocol (OSC/UDP) to HOST:PORT, e.g. VSeeFace "
                             "or EVMC4U (default 127.0.0.1:39539)")
    parser.add_argument("--vrchat", metavar="HOST:PORT", nargs="?", const="127.0.0.1:9000",
                        help="also send VRChat OSC trackers to HOST:PORT (default 127.0.0.1:9000)")


def overrides_of(args: argparse.Namespace) -> dict[str, Any]:
    """CLI flags as dotted config keys (None = not given, keeps the file's value); ``--vmc`` and
    ``--vrchat`` add ``[[output]]`` tables after the file's."""
    extra = [{"kind": kind, "target": target}
             for kind, target in (("vmc", args.vmc), ("vrchat", args.vrchat)) if target]
    return {"publish.endpoints": args.pub, "publish.sndhwm": args.sndhwm,
            "output": extra or None}


def run(args: argparse.Namespace) -> int:
    """Start the daemon in this process; returns when it stops."""
    if (args.fast or args.loop) and not args.replay:
        raise WiimocapError("--fast and --loop need --replay")
    if args.kernel != "none" and not args.simulate:
        raise WiimocapError("--kernel needs --simulate")
    if args.seconds is not None and not args.seconds > 0:
        raise WiimocapError(f"--seconds: expected > 0, got {args.seconds}")
    spec = SourceSpec(replay=args.replay, fast=args.fast, loop=args.loop,
                      simulate=args.simulate, profile=args.profile,
                      kernel=None if args.kernel == "none" else args.kernel)
    return run_daemon(config_path=args.config, overrides=overrides_of(args), spec=spec,
                      cli_model=args.model, seconds=args.seconds,
                      wait_subscriber_s=args.wait_subscriber)
