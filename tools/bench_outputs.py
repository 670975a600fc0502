"""The app outputs measured from outside (tools/bench-outputs): VMC and VRChat OSC as apps get them.

Runs ``wiimocapd run --replay fixtures/demo.hid --loop --vmc 127.0.0.1:P --vrchat 127.0.0.1:Q``
on the real clock and listens on both ports with python-osc's parser (an implementation
independent of ours). Reports, per output: datagrams/s, frames/s (one ``/VMC/Ext/T`` per frame),
the largest datagram, the distinct VMC bone names, how far any quaternion is from unit length,
that ``/VMC/Ext/Root/Pos`` and ``/VMC/Ext/OK`` arrive; the mean rotation of every bone from its
T-pose; and the VRChat trackers' message rates and the hip tracker's height. Exit status 1 when
an acceptance figure of issue 20 fails.
"""

from __future__ import annotations

import argparse
import collections
import math
import os
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

from pythonosc.osc_bundle import OscBundle
from pythonosc.osc_message import OscMessage

ROOT = Path(__file__).resolve().parent.parent


def free_udp_port() -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    s.settimeout(0.2)
    return s


def messages_of(packet: bytes) -> list[Any]:
    if OscBundle.dgram_is_bundle(packet):
        out = []
        for content in OscBundle(packet):
            out.extend(messages_of(content.dgram) if isinstance(content, OscBundle) else [content])
        return out
    return [OscMessage(packet)]


class Receiver(threading.Thread):
    """Collects every datagram on one socket after the first one arrived, for ``seconds``."""

    def __init__(self, sock: socket.socket, seconds: float) -> None:
        super().__init__(daemon=True)
        self.sock, self.seconds = sock, seconds
        self.packets: list[bytes] = []
        self.t_first: float | None = None

    def run(self) -> None:
        deadline = None
        while deadline is None or time.monotonic() < deadline:
            try:
                data, _ = self.sock.recvfrom(65536)
            except TimeoutError:
                if self.t_first is None and time.monotonic() > START + 60:
                    return
                continue
            if self.t_first is None:
                self.t_first = time.monotonic()
                deadline = self.t_first + self.seconds
            self.packets.append(data)


START = time.monotonic()


def angle_deg(xyzw: list[float]) -> float:
    norm = math.sqrt(sum(c * c for c in xyzw))
    return math.degrees(2.0 * math.acos(min(1.0, abs(xyzw[3]) / norm)))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=20.0, help="listening time (default 20)")
    ap.add_argument("--recording", default=str(ROOT / "fixtures" / "demo.hid"))
    ap.add_argument("--height", type=float, default=1.70, help="[body] height_m (default 1.70)")
    args = ap.parse_args(argv)

    vmc_sock, vrc_sock = free_udp_port(), free_udp_port()
    vmc_port, vrc_port = vmc_sock.getsockname()[1], vrc_sock.getsockname()[1]
    cfg = Path(os.environ.get("TMPDIR", "/tmp")) / f"bench-outputs-{os.getpid()}.toml"
    cfg.write_text(f"[body]\nheight_m = {args.height}\n")
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        pub = f"tcp://127.0.0.1:{s.getsockname()[1]}"
    cmd = [sys.executable, "-m", "wiimocapd", "--log-level", "warning", "run", "--config",
           str(cfg), "--replay", args.recording, "--loop", "--pub", pub,
           "--vmc", f"127.0.0.1:{vmc_port}", "--vrchat", f"127.0.0.1:{vrc_port}",
           "--seconds", str(args.seconds + 15)]
    print("daemon:", " ".join(cmd[2:]), flush=True)
    vmc, vrc = Receiver(vmc_sock, args.seconds), Receiver(vrc_sock, args.seconds)
    vmc.start()
    vrc.start()
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}
    proc = subprocess.Popen(cmd, env=env, stderr=subprocess.PIPE, text=True)
    try:
        vmc.join()
        vrc.join()
    finally:
        proc.terminate()
        _, err = proc.communicate(timeout=20)
        cfg.unlink(missing_ok=True)
    if not vmc.packets or not vrc.packets:
        print("no datagrams received; daemon stderr:\n" + err[-2000:])
        return 1

    ok = True
    # --- VMC
    addrs: collections.Counter[str] = collections.Counter()
    bones: dict[str, list[list[float]]] = collections.defaultdict(list)
    worst_norm = 0.0
    for p in vmc.packets:
        for m in messages_of(p):
            addrs[m.address] += 1
            if m.address == "/VMC/Ext/Bone/Pos":
                q = list(m.params[4:8])
                bones[m.params[0]].append(q)
                worst_norm = max(worst_norm, abs(math.sqrt(sum(c * c for c in q)) - 1.0))
    span = args.seconds
    print(f"\nVMC ({len(vmc.packets)} datagrams in {span:g} s)")
    print(f"  datagrams/s {len(vmc.packets) / span:.1f}, frames/s (/VMC/Ext/T) "
          f"{addrs['/VMC/Ext/T'] / span:.1f}, largest datagram {max(map(len, vmc.packets))} B")
    print(f"  /VMC/Ext/OK {addrs['/VMC/Ext/OK']}, /VMC/Ext/Root/Pos {addrs['/VMC/Ext/Root/Pos']},"
          f" /VMC/Ext/Bone/Pos {addrs['/VMC/Ext/Bone/Pos']} for {len(bones)} distinct bones")
    print(f"  max |quaternion norm - 1| {worst_norm:.2e}")
    print("  mean rotation from the T-pose, degrees:")
    for name, qs in bones.items():
        print(f"    {name:14s} {sum(angle_deg(q) for q in qs) / len(qs):6.1f}")
    legs = {n: sum(angle_deg(q) for q in bones[n]) / len(bones[n])
            for n in ("LeftUpperLeg", "RightUpperLeg") if n in bones}
    checks = [
        (len(vmc.packets) / span >= 55, "VMC >= 55 bundles/s"),
        (addrs["/VMC/Ext/T"] / span >= 55, "VMC >= 55 frames/s"),
        (len(bones) >= 15, "VMC >= 15 distinct bones"),
        (worst_norm < 1e-5, "VMC unit quaternions"),
        (addrs["/VMC/Ext/Root/Pos"] > 0 and addrs["/VMC/Ext/OK"] > 0, "VMC Root/Pos and OK"),
        (len(legs) == 2 and max(legs.values()) < 40.0, "upper legs < 40 deg from T-pose"),
        (max(map(len, vmc.packets)) <= 1400, "datagrams <= 1400 bytes"),
    ]
    # --- VRChat
    vaddrs: collections.Counter[str] = collections.Counter()
    hip_y: list[float] = []
    for p in vrc.packets:
        for m in messages_of(p):
            vaddrs[m.address] += 1
            if m.address == "/tracking/trackers/1/position":
                hip_y.append(float(m.params[1]))
    print(f"\nVRChat ({len(vrc.packets)} datagrams in {span:g} s, height {args.height:g} m)")
    for a in sorted(vaddrs):
        print(f"  {a:34s} {vaddrs[a] / span:6.1f}/s")
    hip_y.sort()
    print(f"  hip tracker y: mean {sum(hip_y) / len(hip_y):.3f} m, p5 "
          f"{hip_y[len(hip_y) // 20]:.3f}, p95 {hip_y[len(hip_y) * 19 // 20]:.3f}, "
          f"min {hip_y[0]:.3f}, max {hip_y[-1]:.3f}")
    want = {f"/tracking/trackers/{n}/{k}" for n in range(1, 9) for k in ("position", "rotation")}
    checks += [
        (want <= set(vaddrs) and min(vaddrs[a] for a in want) / span >= 55,
         "VRChat: 8 trackers' position and rotation at >= 55/s"),
        (0.8 <= sum(hip_y) / len(hip_y) <= 1.1, "VRChat hip at 0.8-1.1 m"),
    ]
    print()
    for good, what in checks:
        print(f"  {'PASS' if good else 'FAIL'}  {what}")
        ok &= good
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
