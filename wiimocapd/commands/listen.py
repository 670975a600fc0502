"""Subscribe to a running daemon and print what it publishes, with rates.

Default endpoint ``tcp://127.0.0.1:5556``. Per pose a compact line (``seq``, ``t``, cluster,
flags and the first joints as ``w,x,y,z``) about 10 times a second, plus a rate line every second:
pose rate, gaps in ``seq`` (lost messages), latency from the daemon's ``t_pub`` to receipt
(meaningful on one host or with synced clocks). The skeleton is printed when it first arrives and
when it changes; ``status`` as one line per second. ``--json`` prints every message as one JSON
object per line instead (for scripts). Stops after ``--seconds`` / ``--count`` poses, or Ctrl-C.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Callable
from typing import Any, TextIO

from ..publish import wire
from ..publish.publisher import DEFAULT_ENDPOINT, Subscriber

RATE_PERIOD_S = 1.0


class StreamStats:
    """Rates of the pose stream as a client sees it: Hz, seq gaps, publish-to-receive latency."""

    def __init__(self, clock: Callable[[], float] = time.monotonic) -> None:
        self.clock = clock
        self.t0 = clock()
        self.window_t0 = self.t0
        self.poses = 0
        self.window_poses = 0
        self.gaps = 0
        self.lost = 0
        self.window_latency_ms: list[float] = []
        self.last_seq: int | None = None
        self.joints_version: int | None = None

    def pose(self, body: dict[str, Any]) -> None:
        """Count one pose."""
        seq = int(body["seq"])
        if self.last_seq is not None and seq != self.last_seq + 1:
            self.gaps += 1
            self.lost += max(0, seq - self.last_seq - 1)
        self.last_seq = seq
        self.poses += 1
        self.window_poses += 1
        self.window_latency_ms.append((time.time() - float(body["t_pub"])) * 1000.0)

    def rate_line(self) -> str | None:
        """Every RATE_PERIOD_S: ``rate 60.0 Hz  seq gaps 0 (lost 0)  latency p50/max ms``."""
        now = self.clock()
        span = now - self.window_t0
        if span < RATE_PERIOD_S:
            return None
        lat = sorted(self.window_latency_ms)
        lat_s = (f"latency p50 {lat[len(lat) // 2]:.2f} ms, max {lat[-1]:.2f} ms" if lat
                 else "latency -")
        line = (f"rate {self.window_poses / span:5.1f} Hz  poses {self.poses}  seq gaps "
                f"{self.gaps} (lost {self.lost})  {lat_s}")
        self.window_t0, self.window_poses, self.window_latency_ms = now, 0, []
        return line


def _quat(q: list[float]) -> str:
    return ",".join(f"{c:+.3f}" for c in q)


def pose_line(body: dict[str, Any], names: list[str] | None, n_joints: int = 3) -> str:
    """``seq 120 t 2.017  c 3  Hips +1.000,+0.000,... | Spine ...  [flags]``."""
    quats = body["quat"]
    parts = []
    for i, q in enumerate(quats[:n_joints]):
        label = names[i] if names is not None and i < len(names) else f"j{i}"
        parts.append(f"{label} {_quat(q)}")
    flags = body.get("flags") or []
    tail = f"  [{' '.join(flags)}]" if flags else ""
    missing = body.get("missing") or []
    if missing:
        tail += f" missing: {','.join(missing)}"
    return (f"seq {body['seq']:6d}  t {body['t']:9.3f}  c {body['cluster']:3d}  "
            + " | ".join(parts) + tail)


def status_line(body: dict[str, Any]) -> str:
    """``status  0:streaming 100Hz bat 75%  1:lost ...``."""
    rows = []
    for c in body["controllers"]:
        bat = f" bat {round(100 * c['battery'])}%" if c.get("battery") is not None else ""
        rows.append(f"{c['slot']}:{c['state']} {c['reports_per_s']:.0f}/s drop {c['dropped']}"
                    f"{bat}")
    m = body.get("mounting")
    if isinstance(m, dict):
        pose = f" {m['pose']}" if isinstance(m.get("pose"), str) else ""
        rows.append(f"mounting:{m.get('state')}{pose}")
    return "status  " + "  ".join(rows)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Flags of ``wiimocapd listen``."""
    parser.add_argument("endpoint", nargs="?", default=DEFAULT_ENDPOINT,
                        help=f"daemon endpoint (default {DEFAULT_ENDPOINT})")
    parser.add_argument("--topics", nargs="+", default=["pose", "skeleton", "status"],
                        metavar="TOPIC",
                        help="topics to subscribe to (default: pose skeleton status; "
                             "add sensors for the raw accelerations)")
    parser.add_argument("--seconds", type=float, default=None, metavar="N",
                        help="stop after N seconds")
    parser.add_argument("--count", type=int, default=None, metavar="N",
                        help="stop after N poses")
    parser.add_argument("--json", action="store_true",
                        help="every message as one JSON line {topic, ...body}")
    parser.add_argument("--every-pose", action="store_true",
                        help="a line per pose instead of ~10 per second")
    parser.add_argument("--joints", type=int, default=3, metavar="N",
                        help="joints shown per pose line (default 3)")
    parser.add_argument("--server-key", metavar="Z85",
                        help="the daemon's CURVE public key, when it serves CURVE")


def _emit(out: TextIO, text: str) -> None:
    out.write(text + "\n")
    out.flush()


def run(args: argparse.Namespace) -> int:
    """Print messages until ``--seconds``, ``--count`` or Ctrl-C; 0, or 1 if nothing came."""
    out = sys.stdout
    stats = StreamStats()
    deadline = None if args.seconds is None else time.monotonic() + args.seconds
    names: list[str] | None = None
    every = 1 if args.every_pose else 6  # 60 Hz -> 10 lines a second
    got_any = False
    last_status = 0.0
    with Subscriber(args.endpoint, args.topics, rcvhwm=1000,
                    curve_server_key=args.server_key) as sub:
        if not args.json:
            _emit(out, f"listening on {args.endpoint} for {', '.join(args.topics)} (Ctrl-C stops)")
        try:
            while True:
                if deadline is not None and time.monotonic() >= deadline:
                    break
                if args.count is not None and stats.poses >= args.count:
                    break
                wait = 0.5 if deadline is None else max(0.0, min(0.5, deadline -
                                                                 time.monotonic()))
                msg = sub.recv(timeout_s=wait)
                if msg is None:
                    line = stats.rate_line()
                    if line and not args.json:
                        _emit(out, line)
                    continue
                got_any = True
                topic, body = msg
                if args.json:
                    _emit(out, json.dumps({"topic": topic, **body}, separators=(",", ":")))
                    if topic == wire.TOPIC_POSE:
                        stats.pose(body)
                    continue
                if topic == wire.TOPIC_SKELETON:
                    if body["joints_version"] != stats.joints_version:
                        stats.joints_version = body["joints_version"]
                        names = list(body["joints"])
                        _emit(out, f"skeleton v{body['joints_version']}: {len(names)} joints "
                                   f"{' '.join(names)}")
                elif topic == wire.TOPIC_POSE:
                    stats.pose(body)
                    if (stats.poses - 1) % every == 0:
                        _emit(out, pose_line(body, names, args.joints))
                elif topic == wire.TOPIC_STATUS:
                    now = time.monotonic()
                    if now - last_status >= 0.9:
                        last_status = now
                        _emit(out, status_line(body))
                elif topic == wire.TOPIC_SENSORS:
                    if args.every_pose:
                        _emit(out, "sensors " + " ".join(
                            f"{n} {a[0]:+.2f},{a[1]:+.2f},{a[2]:+.2f}"
                            for n, a in zip(body["names"], body["accel_g"], strict=True)))
                line = stats.rate_line()
                if line:
                    _emit(out, line)
        except KeyboardInterrupt:
            pass
    if not args.json:
        _emit(out, f"received {stats.poses} poses, {stats.gaps} seq gaps ({stats.lost} lost)")
    return 0 if got_any else 1
