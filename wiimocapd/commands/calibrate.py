"""Calibrate how the remotes are strapped on, guided, while the daemon keeps streaming.

Talks to the running daemon over its local control socket (``control.socket``, default
``/run/wiimocapd/control.sock``; owner-only, the daemon's user). The remotes' LEDs and rumble
guide you through two still poses; this command says the same in the terminal:

  1. stand straight, arms hanging at your sides, palms to your thighs, feet forward;
  2. arms straight forward at shoulder height, palms facing each other, knees bent into a slight
     squat, knees over the toes.

Each pose: 3 s to get into it (LEDs blink), 2 s held still (LEDs steady); a rumble marks each
step. Holding A+B on any remote for 2 s starts the same sequence without a terminal. The
result is kept per remote in the state folder and loaded at every start; a calibration whose
poses were not still or not distinct is refused (the message names the sensor) and the previous
one stays. ``--status`` prints the calibration state only.
"""

from __future__ import annotations

import argparse
import json
import sys


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--socket", metavar="PATH", help="the daemon's control socket (default: "
                   "control.socket of the config, else the standard places)")
    p.add_argument("--config", metavar="FILE", help="config file (default: /etc/wiimocapd)")
    p.add_argument("--status", action="store_true", help="print the calibration state and exit")
    p.add_argument("--json", action="store_true", help="print the daemon's messages as JSON")
    p.add_argument("--timeout", type=float, default=60.0, metavar="S",
                   help="give up when the daemon says nothing for S seconds (default 60)")


def _line(msg: dict[str, object]) -> str | None:
    ev = msg.get("event")
    if ev == "accepted":
        return "calibration accepted: follow the remotes' LEDs (and this terminal)"
    if ev == "started":
        return f"started ({msg.get('source')}): sensors {', '.join(msg.get('sensors', []))}"  # type: ignore[arg-type]
    if ev == "prepare":
        return (f"pose {msg.get('index')}/{msg.get('of')} '{msg.get('pose')}': "
                f"{msg.get('instruction')} ({msg.get('seconds'):.0f} s to get there)")
    if ev == "hold":
        return f"  hold still ({msg.get('seconds'):.0f} s) ..."
    if ev == "done":
        rows = [f"calibrated: saved {', '.join(msg.get('saved', [])) or '(not saved)'}"]  # type: ignore[arg-type]
        for name, q in msg.get("sensors", {}).items():  # type: ignore[attr-defined]
            rows.append(f"  {name:11} corrected {q['angle_deg']:5.1f}°  poses "
                        f"{q['separation_deg']:5.1f}° apart  held within {q['still_deg']:.1f}°  "
                        f"off template {q['mismatch_deg']:.1f}°")
        return "\n".join(rows)
    if ev == "refused":
        return "refused, the previous calibration stays:\n  " + "\n  ".join(
            msg.get("problems", [str(msg.get("message"))]))  # type: ignore[arg-type]
    return None


def run(args: argparse.Namespace) -> int:
    from ..config import load_config
    from ..control import find_socket, request
    from ..errors import WiimocapError

    configured = args.socket or ""
    if not configured:
        try:
            configured = load_config(args.config).control.socket
        except WiimocapError:
            if args.config:
                raise
    path = find_socket(configured)
    result = 1
    for msg in request(path, "status" if args.status else "calibrate", args.timeout):
        if args.json:
            print(json.dumps(msg), flush=True)
        if msg.get("ok") is False:
            if not args.json:
                print(f"wiimocapd calibrate: {msg.get('error')}", file=sys.stderr)
            return 1
        if args.status and "mounting" in msg:
            if not args.json:
                m = msg["mounting"]
                print(f"state: {m.get('state')}" + (f" ({m.get('pose')})" if m.get("pose") else ""))
                print(f"calibrated: {', '.join(m.get('calibrated', [])) or 'none'}")
                if m.get("needed"):
                    print(f"needed: {', '.join(m['needed'])} (hold {m.get('trigger')} for 2 s, "
                          "or run wiimocapd calibrate)")
            return 0
        if not args.json:
            text = _line(msg)
            if text:
                print(text, flush=True)
        if msg.get("event") == "done":
            result = 0
        elif msg.get("event") == "refused":
            result = 1
    return result
