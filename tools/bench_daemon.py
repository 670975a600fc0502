"""Daemon benchmark (tools/bench-daemon): the whole daemon in a subprocess, measured from outside.

By default ``wiimocapd run --replay fixtures/demo.hid --loop`` on the real clock: the recorded
reports of four Wii Remotes + Nunchuks (~100 Hz each, realistic link) of a held-out walk whose
mocap is known (``fixtures/demo.gt.bvh``), through the same sessions, snapshot buffer, model and
PUB socket as live controllers, with the bundled model, under ``PR_SET_MDWE`` (what the unit's
``MemoryDenyWriteExecute=yes`` enforces: no page may become executable after it was writable, so
no JIT). ``--simulate`` runs four simulated remotes with one reader thread each instead (no
ground truth, so no lag). One run reports:

- poses published against the expected ``seconds x 60``;
- latency from a report's arrival to its pose's publication, p50/p99 (the daemon's own figure);
- motion-to-pose lag: ``lag_ms`` (``wiimocapd.model.metrics``, docs/model.md) of the poses a
  subscriber received, against the mocap, per pass of the recording, beside ``wiimocapd eval
  --smooth causal`` on the same recording; and how long after its tick a pose reached the
  subscriber (so a client sees the motion about lag + that late);
- the model step inside the daemon and the tick jitter (the daemon's own figures);
- CPU: the daemon's CPU time over wall time in % of one core, and how busy each core of the
  host was meanwhile (every process: the host's load during the run);
- RSS at the start, maximum and end, and whether a JIT (llvmlite/numba) is mapped;
- 10 subscribers: 9 reading every pose, 1 stalled (RCVHWM 1, never reads).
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

#: Runs ``wiimocapd`` after PR_SET_MDWE(PR_MDWE_REFUSE_EXEC_GAIN) and logs whether it took.
UNDER_MDWE = """
import ctypes, json, sys
libc = ctypes.CDLL(None, use_errno=True)
on = libc.prctl(65, 1, 0, 0, 0) == 0 and libc.prctl(66, 0, 0, 0, 0) == 1
print("<6>" + json.dumps({"event": "bench_mdwe", "on": on}), file=sys.stderr, flush=True)
from wiimocapd.cli import main
sys.exit(main(sys.argv[1:]))
"""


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


def thread_cpu(pid: int) -> dict[str, float]:
    """CPU seconds of each of a process's threads, summed by thread name (the daemon names its
    threads; the main thread, the tick, is ``tick``)."""
    out: dict[str, float] = {}
    for tid in os.listdir(f"/proc/{pid}/task"):
        try:
            with open(f"/proc/{pid}/task/{tid}/stat") as f:
                head, rest = f.read().rsplit(")", 1)
            fields = rest.split()
            cpu = (int(fields[11]) + int(fields[12])) / CLK_TCK
        except (OSError, ValueError, IndexError):
            continue  # ended meanwhile
        name = "tick" if tid == str(pid) else head.split("(", 1)[1]
        out[name] = out.get(name, 0.0) + cpu
    return out


def per_thread(before: dict[str, float], after: dict[str, float], wall_s: float) -> str:
    """The daemon's threads by CPU while streaming, busiest first (threads under 0.05 %
    together as "other")."""
    pct = {k: 100 * (v - before.get(k, 0.0)) / wall_s for k, v in after.items()}
    shown = sorted(((v, k) for k, v in pct.items() if v >= 0.05), reverse=True)
    rest = sum(v for v in pct.values() if v < 0.05)
    return ", ".join([f"{k} {v:.1f}" for v, k in shown] + [f"other {rest:.1f}"]) + " %"


def host_cpu_times() -> list[tuple[int, int]]:
    """(busy, total) jiffies of each core from /proc/stat (idle and iowait are not busy)."""
    out = []
    with open("/proc/stat") as f:
        for line in f:
            name, *vals = line.split()
            if name.startswith("cpu") and name != "cpu":
                v = [int(x) for x in vals]
                total = sum(v[:8])
                out.append((total - v[3] - v[4], total))
    return out


def jit_mapped(pid: int) -> list[str]:
    """Names of JIT libraries (llvmlite, numba) mapped into the process."""
    try:
        maps = Path(f"/proc/{pid}/maps").read_text()
    except OSError:
        return []
    return sorted({Path(ln.split()[-1]).name for ln in maps.splitlines()
                   if ("llvmlite" in ln or "numba" in ln) and "/" in ln})


def pick_model(arg: str | None) -> Path:
    """--model, else the default model bundled in the package (what the service runs)."""
    from wiimocapd.bundled import model_or_bundled

    return model_or_bundled(arg)


class Readers(threading.Thread):
    """SUB sockets on one poller: poses and seq gaps per socket, and every pose each one got
    (seq, its monotonic receipt, quaternions) for the lag."""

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
        self.last: list[int | None] = [None] * n
        self.first_t: list[float | None] = [None] * n
        self.last_t: list[float | None] = [None] * n
        self.kept: list[list[tuple[int, float, np.ndarray]]] = [[] for _ in range(n)]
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
                    now = time.monotonic()
                    msg = msgpack.unpackb(body)
                    seq = msg["seq"]
                    # one array, not 18 lists: a million small lists would make the
                    # collector pause this thread for 100s of ms and delay the receipts
                    self.kept[i].append((seq, now, np.asarray(msg["quat"], dtype=np.float64)))
                    if self.last[i] is not None and seq != self.last[i] + 1:
                        self.gaps[i] += 1
                    self.last[i] = seq
                    self.counts[i] += 1
                    self.first_t[i] = self.first_t[i] or now
                    self.last_t[i] = now


def pct(v: list[float] | np.ndarray, q: float) -> float:
    return float(np.percentile(v, q)) if len(v) else float("nan")


def motion_lag(kept: list[tuple[int, float, np.ndarray]], pass_starts: list[float],
               recording: Path, bvh: Path, model_path: Path) -> list[tuple[str, str]]:
    """Rows on how far the received poses trail the recording's mocap (see the docstring)."""
    from wiimocapd.commands.evaluate import evaluate_pair, offset_from_comments
    from wiimocapd.model.metrics import angle_errors_deg, lag_ms
    from wiimocapd.model.runtime import load_pose_model
    from wiimocapd.synthesis.sync_take import replay_frames
    from wiimocapd.synthesis.takes import load_take
    from wiimocapd.transports.recording import read_recording

    model = load_pose_model(model_path)
    rec = read_recording(recording)
    n_pass = len(replay_frames(rec, model.layout))  # frames per pass, as the daemon replays
    off = offset_from_comments(rec.comments) or 0.0
    take = load_take(bvh)
    rate = 60.0
    ticks = np.rint((np.arange(take.n_frames) / rate + off) * rate).astype(int) - 1
    ok = (ticks >= 0) & (ticks < n_pass)
    gt = take.pose.local_rotations[ok]
    seqs = np.array([k[0] for k in kept])
    recv = np.array([k[1] for k in kept])
    quats = np.stack([k[2] for k in kept])
    lags, errs = [], []
    for p in range(len(pass_starts)):
        sel = (seqs >= p * n_pass) & (seqs < (p + 1) * n_pass)
        if sel.sum() < n_pass:  # the pass the run stopped in, or poses lost
            continue
        est = np.empty((n_pass, *quats.shape[1:]))
        est[seqs[sel] - p * n_pass] = quats[sel]
        lags.append(lag_ms(est[ticks[ok]], gt, rate))
        errs.append(float(angle_errors_deg(est[ticks[ok]], gt).mean()))
    # how long after its tick (pass start + tick time on the monotonic clock) a pose arrived
    p_of = seqs // n_pass
    known = p_of < len(pass_starts)
    due = np.array(pass_starts)[p_of[known]] + (seqs[known] % n_pass + 1) / rate
    delay_ms = 1000.0 * (recv[known] - due)
    row, _e, _g = evaluate_pair(model, str(bvh), str(recording), smooth="causal")
    if not lags:
        return [("motion-to-pose lag", "no complete pass of the recording received")]
    la = np.array(lags)
    seen_ms = float(np.median(la) + pct(delay_ms, 50))
    return [
        (
            "motion-to-pose lag",
            f"{np.median(la):.1f} ms (lag_ms of the received poses vs the "
            f"mocap; {len(la)} complete passes of {n_pass} frames: "
            f"{la.min():.1f}..{la.max():.1f} ms); angle error "
            f"{np.median(errs):.2f} deg",
        ),
        (
            "  eval, same recording",
            f"lag {row['lag_ms']:.1f} ms, angle error "
            f"{row['angle_err_deg']:.2f} deg (wiimocapd eval --smooth "
            f"causal; the daemon's passes after the first start from "
            f"the previous pass's state)",
        ),
        (
            "  tick -> subscriber",
            f"p50 {pct(delay_ms, 50):.2f} ms, p99 {pct(delay_ms, 99):.2f} "
            f"ms: a client sees the motion ~{abs(seen_ms):.0f} ms "
            f"{'late' if seen_ms >= 0 else 'early'} (lag + this)",
        ),
    ]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=60.0,
                    help="capture time to run, seconds x 60 poses (default 60)")
    ap.add_argument("--model", default=None,
                    help="default: the bundled model (wiimocapd/data/default-model.npz)")
    ap.add_argument("--recording", default=str(ROOT / "fixtures" / "demo.hid"),
                    help="replayed in a loop (default fixtures/demo.hid, a 7.3 s walk)")
    ap.add_argument("--bvh", default=None,
                    help="its ground truth (default: RECORDING's stem + .gt.bvh)")
    ap.add_argument("--simulate", action="store_true",
                    help="four simulated remotes (reader threads) instead of the recording; "
                         "no ground truth, so no lag")
    ap.add_argument("--no-mdwe", action="store_true", help="run the daemon without PR_SET_MDWE")
    ap.add_argument("--subscribers", type=int, default=10)
    args = ap.parse_args()
    model = pick_model(args.model)
    recording = Path(args.recording)
    bvh = Path(args.bvh) if args.bvh else recording.with_name(
        recording.name.removesuffix(".hid") + ".gt.bvh")
    if not args.simulate and not recording.is_file():
        sys.exit(f"{recording}: no such recording")
    from bench_model import host_speed_s  # the yardstick of tools/bench-model

    speed_before = host_speed_s()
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
    source = ["--simulate"] if args.simulate else ["--replay", str(recording), "--loop"]
    argv = ["--log-json", "run", *source, "--model", str(model), "--pub", endpoint,
            "--seconds", str(args.seconds), "--wait-subscriber", "30"]
    cmd = [sys.executable, *(["-m", "wiimocapd"] if args.no_mdwe else ["-c", UNDER_MDWE]), *argv]
    print("$ wiimocapd " + " ".join(argv) + ("" if args.no_mdwe else "   (under PR_SET_MDWE)"),
          file=sys.stderr)
    with open(log_path, "wb") as err:
        proc = subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=err)
        samples = []
        t_stream = None
        host0 = host1 = None
        threads0: dict[str, float] = {}
        threads1: dict[str, float] = {}
        jit: list[str] = []
        while proc.poll() is None:
            time.sleep(1.0)
            try:
                cpu, rss = proc_sample(proc.pid)
                threads = thread_cpu(proc.pid)
                host = host_cpu_times()
                jit = jit_mapped(proc.pid) or jit
            except (FileNotFoundError, ProcessLookupError, IndexError, ValueError):
                break
            now = time.monotonic()
            if t_stream is None and any(readers.counts):
                t_stream = now
            if t_stream is not None and rss > 0:  # rss 0: exited (zombie)
                samples.append((now, cpu, rss))
                host0 = host0 or host
                host1 = host
                threads0 = threads0 or threads
                for k, v in threads.items():  # a sample taken while threads end lacks them
                    threads1[k] = max(v, threads1.get(k, 0.0))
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
    events: dict[str, list[dict]] = {}
    for line in log_path.read_text().splitlines():
        if line.startswith("<") and ">" in line:
            try:
                rec = json.loads(line.split(">", 1)[1])
            except ValueError:
                continue
            events.setdefault(rec.get("event", ""), []).append(rec)
    stopped = (events.get("daemon_stopped") or [{}])[-1]
    if proc.returncode != 0 or not stopped:
        print(f"daemon failed (rc {proc.returncode}); log: {log_path}", file=sys.stderr)
        return 1
    s = np.array(samples)
    cpu_pct = 100 * (s[-1, 1] - s[0, 1]) / (s[-1, 0] - s[0, 0]) if len(s) > 1 else float("nan")
    cores = ", ".join(f"cpu{i} {100 * (b1 - b0) / max(t1 - t0, 1):.0f} %"
                      for i, ((b0, t0), (b1, t1)) in enumerate(zip(host0 or [], host1 or [])))
    rates = [c / (lt - ft) if ft and lt and lt > ft else 0.0
             for c, ft, lt in zip(readers.counts, readers.first_t, readers.last_t, strict=True)]
    expect = round(args.seconds * 60)
    mdwe = (events.get("bench_mdwe") or [{}])[-1].get("on")
    what = ("4 simulated remotes @100 Hz (reader threads, realistic link)" if args.simulate else
            f"replay of {recording.name} in a loop, real clock")
    rows = [
        ("run", f"{args.seconds:.0f} s, {what}, model {model.name}, {platform.machine()}, "
                f"{os.cpu_count()} CPUs; MDWE {'on' if mdwe else 'OFF'}"),
        ("poses published", f"{stopped['seq']}/{expect}, {stopped['pose_hz']:.2f} Hz"),
        ("latency report->publish", f"p50 {stopped['latency_p50_ms']:.2f} ms, "
                                    f"p99 {stopped['latency_p99_ms']:.2f} ms (arrival of a "
                                    f"frame's newest report -> its pose published)"),
    ]
    if not args.simulate:
        starts = [float(e["start_monotonic_s"]) for e in events.get("replay_pass_started", [])]
        # the subscriber that got the most (a late joiner misses the first poses)
        kept = max(readers.kept, key=len)
        rows += motion_lag(kept, starts, recording, bvh, model) if bvh.is_file() else [
            ("motion-to-pose lag", f"no ground truth ({bvh} missing)")]
    rows += [
        ("model step (in daemon)", f"p50 {stopped['step_p50_ms']:.3f} ms, "
                                   f"p99 {stopped['step_p99_ms']:.3f} ms"),
        ("tick jitter |dt-1/60|", f"p50 {stopped['jitter_p50_ms']:.3f} ms, "
                                  f"p99 {stopped['jitter_p99_ms']:.3f} ms"),
        ("CPU (daemon)", f"{cpu_pct:.1f} % of one core (CPU time / wall, while streaming)"),
        ("CPU per thread", per_thread(threads0, threads1, s[-1, 0] - s[0, 0] if len(s) > 1
                                      else float("nan"))),
        ("CPU per core (host)", f"{cores} busy (all processes: the host's load meanwhile)"),
        ("host speed", f"10 M pure-Python additions in {speed_before:.2f} s before, "
                       f"{host_speed_s():.2f} s after (tools/bench-model's yardstick, to "
                       f"compare runs; it does not see every slowdown of a shared VM)"),
        ("RSS (daemon)", f"start {s[0, 2]:.1f} MiB, max {s[:, 2].max():.1f} MiB, "
                         f"end {s[-1, 2]:.1f} MiB; JIT mapped: {', '.join(jit) or 'none'}"),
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
    for sock in readers.socks:
        sock.close()
    ctx.term()
    return 0


if __name__ == "__main__":
    sys.exit(main())
