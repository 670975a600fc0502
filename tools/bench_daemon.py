"""Daemon benchmark (tools/bench-daemon): the whole pipeline in a subprocess, measured from outside.

``wiimocapd run --simulate`` runs 4 simulated Wii Remotes + Nunchuks at 100 Hz on the real clock
(one reader thread each, realistic link profile), the model on every 60 Hz frame and the PUB
socket, exactly as with real controllers. The daemon measures latency (arrival time of the newest
sample in a frame -> its pose published) and tick jitter (|tick interval - 1/60 s|) itself and
logs them in its ``daemon_stopped`` line; this script samples its CPU time and RSS from /proc and
runs 10 subscribers: 9 reading every pose, 1 stalled (RCVHWM 1, never reads).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import zmq

ROOT = Path(__file__).resolve().parents[1]
CLK_TCK = os.sysconf("SC_CLK_TCK")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def proc_sample(pid: int) -> tuple[float, float]:
    """(CPU seconds user+system, RSS MiB) of a process."""
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    cpu = (int(fields[11]) + int(fields[12])) / CLK_TCK
    rss_kib = 0
    with open(f"/proc/{pid}/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                rss_kib = int(line.split()[1])
    return cpu, rss_kib / 1024


def pick_model(arg: str | None) -> Path:
    """--model, else the default model bundled in the package (what the service runs)."""
    from wiimocapd.bundled import model_or_bundled

    return model_or_bundled(arg)


class Readers(threading.Thread):
    """9 active SUB sockets on one poller: poses and seq gaps per socket."""

    def __init__(self, ctx: zmq.Context, endpoint: str, n: int) -> None:
        super().__init__(daemon=True)
        self.socks = []
        for _ in range(n):
            s = ctx.socket(zmq.SUB)
            s.setsockopt(zmq.RCVHWM, 1000)
            s.setsockopt(zmq.LINGER, 0)
            s.subscribe(b"pose")
            s.connect(endpoint)
            self.socks.append(s)
        self.counts = [0] * n
        self.gaps = [0] * n
        self.last = [None] * n
        self.first_t: list[float | None] = [None] * n
        self.last_t: list[float | None] = [None] * n
        self.stop = threading.Event()

    def run(self) -> None:
        import msgpack

        poller = zmq.Poller()
        for s in self.socks:
            poller.register(s, zmq.POLLIN)
        index = {s: i for i, s in enumerate(self.socks)}
        while not self.stop.is_set():
            for s, _ in poller.poll(100):
                i = index[s]
                while True:
                    try:
                        _, body = s.recv_multipart(zmq.NOBLOCK)
                    except zmq.Again:
                        break
                    seq = msgpack.unpackb(body)["seq"]
                    now = time.monotonic()
                    if self.last[i] is not None and seq != self.last[i] + 1:
                        self.gaps[i] += 1
                    self.last[i] = seq
                    self.counts[i] += 1
                    self.first_t[i] = self.first_t[i] or now
                    self.last_t[i] = now


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=120.0)
    ap.add_argument("--model", default=None)
    ap.add_argument("--subscribers", type=int, default=10)
    args = ap.parse_args()
    model = pick_model(args.model)
    endpoint = f"tcp://127.0.0.1:{free_port()}"
    ctx = zmq.Context()
    readers = Readers(ctx, endpoint, args.subscribers - 1)
    stalled = ctx.socket(zmq.SUB)
    stalled.setsockopt(zmq.RCVHWM, 1)
    stalled.setsockopt(zmq.LINGER, 0)
    stalled.subscribe(b"")
    stalled.connect(endpoint)
    readers.start()
    log_path = Path(tempfile.gettempdir()) / "wiimocapd-bench-daemon.log"
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1", PYTHONUNBUFFERED="1")
    cmd = [sys.executable, "-m", "wiimocapd", "--log-json", "run", "--simulate", "--model",
           str(model), "--pub", endpoint, "--seconds", str(args.seconds),
           "--wait-subscriber", "30"]
    print("$ " + " ".join(cmd[1:]), file=sys.stderr)
    with open(log_path, "wb") as err:
        proc = subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=err)
        samples = []
        t_stream = None
        while proc.poll() is None:
            time.sleep(1.0)
            try:
                cpu, rss = proc_sample(proc.pid)
            except (FileNotFoundError, ProcessLookupError, IndexError, ValueError):
                break
            now = time.monotonic()
            if t_stream is None and any(readers.counts):
                t_stream = now
            if t_stream is not None and rss > 0:  # rss 0: exited (zombie)
                samples.append((now, cpu, rss))
        proc.wait()
    time.sleep(0.3)
    readers.stop.set()
    readers.join(2)
    drained = 0
    while True:  # what the stalled subscriber holds at the end
        try:
            stalled.recv_multipart(zmq.NOBLOCK)
            drained += 1
        except zmq.Again:
            break
    stopped = {}
    for line in log_path.read_text().splitlines():
        if '"daemon_stopped"' in line:
            stopped = json.loads(line.split(">", 1)[1])
    if proc.returncode != 0 or not stopped:
        print(f"daemon failed (rc {proc.returncode}); log: {log_path}", file=sys.stderr)
        return 1
    s = np.array(samples)
    cpu_pct = 100 * (s[-1, 1] - s[0, 1]) / (s[-1, 0] - s[0, 0]) if len(s) > 1 else float("nan")
    rates = [c / (lt - ft) if ft and lt and lt > ft else 0.0
             for c, ft, lt in zip(readers.counts, readers.first_t, readers.last_t, strict=True)]
    expect = round(args.seconds * 60)
    rows = [
        ("run", f"{args.seconds:.0f} s, 4 simulated remotes @100 Hz (realistic link), "
                f"model {model.name}, {platform.machine()}, {os.cpu_count()} CPUs"),
        ("poses published", f"{stopped['seq']} (expected {expect}), "
                            f"{stopped['pose_hz']:.2f} Hz"),
        ("latency arrival->publish", f"p50 {stopped['latency_p50_ms']:.2f} ms, "
                                     f"p99 {stopped['latency_p99_ms']:.2f} ms"),
        ("tick jitter |dt-1/60|", f"p50 {stopped['jitter_p50_ms']:.3f} ms, "
                                  f"p99 {stopped['jitter_p99_ms']:.3f} ms"),
        ("model step", f"p50 {stopped['step_p50_ms']:.3f} ms, p99 {stopped['step_p99_ms']:.3f} ms"),
        ("CPU (daemon)", f"{cpu_pct:.1f} % of one core (CPU time / wall, while streaming)"),
        ("RSS (daemon)", f"start {s[0, 2]:.1f} MiB, max {s[:, 2].max():.1f} MiB, "
                         f"end {s[-1, 2]:.1f} MiB"),
        (f"{len(rates)} active subscribers", f"{min(rates):.2f}..{max(rates):.2f} Hz, poses "
                                             f"{min(readers.counts)}..{max(readers.counts)}, "
                                             f"seq gaps {sum(readers.gaps)}"),
        ("1 stalled subscriber", f"RCVHWM 1, never read; {drained} message(s) queued at the end; "
                                 f"daemon send refusals {stopped.get('send_refused')}"),
    ]
    width = max(len(k) for k, _ in rows)
    print(f"{'metric':<{width}}  value")
    print(f"{'-' * width}  {'-' * 60}")
    for k, v in rows:
        print(f"{k:<{width}}  {v}")
    stalled.close()
    readers_socks = readers.socks
    for sock in readers_socks:
        sock.close()
    ctx.term()
    return 0


if __name__ == "__main__":
    sys.exit(main())
