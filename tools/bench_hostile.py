"""Hostile probes against a live ``wiimocapd run --simulate`` (tools/bench-hostile).

Each probe starts its own daemon in a subprocess (4 simulated remotes on the real clock, the
bundled model, a loopback endpoint), watches it with one well-behaved subscriber in this
process and attacks it from other processes; it prints what it measured:

* ``subscription``: one 50 MB subscription; ``subscriptions``: 200,000 distinct random ones
  (32 bytes each) from one peer; ``crowd``: 1,000 subscribers connecting at once. During each:
  the longest gap between two poses at the watcher and the daemon's own worst tick interval,
  RSS growth (peak and after), then SIGTERM under attack and the time until the process is gone.
* ``lag``: a model with a lag of 1,000,000 frames (written with a valid content hash, so only
  the lag bound can refuse it): refused at start (exit status, stderr lines); then copied over
  the running model and SIGHUP: the daemon keeps running the old one, ``seq`` contiguous.
* ``stop``: SIGSTOP for 2 s, SIGCONT: the most poses within any 8 ms, ``seq`` contiguous,
  the ``time_jump`` flag and log line.
* ``reload``: SIGHUP that adds an endpoint to ``[publish]`` (the watcher's endpoint stays):
  seq gaps at the watcher, and the worst pose gap while the model is reloaded.
* ``early-hup``: SIGHUP 0.2 s after the process starts (before the model is loaded): the daemon
  must come up and reload once.
* ``soak``: ``--soak-minutes`` (default 10; an hour: 60) with one subscriber: RSS every 10 s,
  the growth rate after the first 2 minutes (least squares), poses received vs expected.

Usage: tools/bench-hostile [PROBE ...] [--soak-minutes M]; default every probe but the soak.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import zmq

ROOT = Path(__file__).resolve().parents[1]
MODEL = ROOT / "wiimocapd" / "data" / "default-model.npz"
PROBES = ("subscription", "subscriptions", "crowd", "lag", "stop", "reload", "early-hup")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def rss_mb(pid: int) -> float:
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) / 1024
    except OSError:
        pass
    return float("nan")


def env() -> dict[str, str]:
    e = dict(os.environ, PYTHONUNBUFFERED="1", OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1")
    e.pop("NOTIFY_SOCKET", None)
    e.pop("WATCHDOG_USEC", None)
    return e


def set_autogroup_nice(pid: int, nice: int) -> None:
    """With the kernel's autogroups (``/proc/sys/kernel/sched_autogroup_enabled``) processes
    share CPU per session, and a nice value only counts inside one: the daemon runs in a session
    of its own (as a service runs in a cgroup of its own, apart from the clients attacking it),
    and ``--nice`` also applies to that session's share."""
    if nice:
        try:
            Path(f"/proc/{pid}/autogroup").write_text(str(nice))
        except OSError:
            pass


class Daemon:
    """``wiimocapd --log-json run --simulate`` with its stderr (JSON lines) in a file, in a
    session of its own (:func:`set_autogroup_nice`)."""

    nice = 0

    def __init__(self, workdir: Path, config: str, name: str = "daemon") -> None:
        self.log_path = workdir / f"{name}.log"
        self.config_path = workdir / f"{name}.toml"
        self.config_path.write_text(config)
        self._log = open(self.log_path, "wb")  # noqa: SIM115 - closed in stop()
        self.started = time.monotonic()
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "wiimocapd", "--log-json", "run", "--simulate", "--config",
             str(self.config_path)], cwd=ROOT, env=env(), stdout=subprocess.DEVNULL,
            stderr=self._log, start_new_session=True)
        if Daemon.nice:  # at once: the model load and the first frame are seconds away
            os.setpriority(os.PRIO_PROCESS, self.proc.pid, Daemon.nice)
        set_autogroup_nice(self.proc.pid, Daemon.nice)

    def events(self) -> list[dict[str, Any]]:
        out = []
        for line in self.log_path.read_text(errors="replace").splitlines():
            brace = line.find("{")
            if brace >= 0:
                try:
                    out.append(json.loads(line[brace:]))
                except json.JSONDecodeError:
                    pass
        return out

    def wait_for(self, event: str, timeout_s: float = 60.0) -> dict[str, Any]:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            for ev in self.events():
                if ev.get("event") == event:
                    return ev
            if self.proc.poll() is not None:
                raise RuntimeError(f"daemon exited ({self.proc.returncode}) before {event}: "
                                   f"{self.log_path.read_text()[-2000:]}")
            time.sleep(0.05)
        raise TimeoutError(f"no {event} within {timeout_s} s")

    def stop(self, timeout_s: float = 10.0) -> float:
        """SIGTERM; seconds until the process is gone (killed after ``timeout_s``)."""
        t0 = time.monotonic()
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout_s)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self._log.close()
        return time.monotonic() - t0


def config_text(endpoints: list[str], model: Path | None = None, extra: str = "") -> str:
    eps = ", ".join(f'"{e}"' for e in endpoints)
    mp = f'[model]\npath = "{model}"\n' if model else ""
    return f"{mp}[publish]\nendpoints = [{eps}]\nsndhwm = 1000\n{extra}"


@dataclass
class Watcher:
    """One well-behaved subscriber in a thread: every pose's arrival time, seq, t and flags."""

    endpoint: str
    arrivals: list[float] = field(default_factory=list)
    seqs: list[int] = field(default_factory=list)
    ts: list[float] = field(default_factory=list)
    t_pubs: list[float] = field(default_factory=list)
    flags: list[list[str]] = field(default_factory=list)
    versions: list[int] = field(default_factory=list)

    def __post_init__(self) -> None:
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        import msgpack

        ctx = zmq.Context()
        sub = ctx.socket(zmq.SUB)
        sub.setsockopt(zmq.RCVHWM, 100_000)
        sub.setsockopt(zmq.LINGER, 0)
        sub.setsockopt(zmq.SUBSCRIBE, b"pose")
        sub.connect(self.endpoint)
        while not self._stop.is_set():
            if not sub.poll(100):
                continue
            while True:
                try:
                    _, body = sub.recv_multipart(zmq.NOBLOCK)
                except zmq.Again:
                    break
                now = time.monotonic()
                m = msgpack.unpackb(body)
                self.arrivals.append(now)
                self.seqs.append(int(m["seq"]))
                self.ts.append(float(m["t"]))
                self.t_pubs.append(float(m["t_pub"]))
                self.flags.append(list(m.get("flags", [])))
                self.versions.append(int(m["joints_version"]))
        sub.close()
        ctx.term()

    def wait_first(self, timeout_s: float = 30.0) -> None:
        deadline = time.monotonic() + timeout_s
        while not self.seqs and time.monotonic() < deadline:
            time.sleep(0.02)
        if not self.seqs:
            raise TimeoutError(f"no pose at {self.endpoint} within {timeout_s} s")

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2)

    def seq_gaps(self, since: int = 0) -> int:
        s = np.asarray(self.seqs[since:])
        return int(np.sum(np.diff(s) - 1)) if len(s) > 1 else 0

    def max_gap_ms(self, t0: float, t1: float) -> float:
        a = np.asarray(self.arrivals)
        a = a[(a >= t0) & (a <= t1)]
        return float(np.diff(a).max() * 1000) if len(a) > 1 else float("nan")

    def gaps_over(self, t0: float, t1: float, ms: float) -> list[tuple[float, float]]:
        """(start relative to t0, length ms) of every arrival gap longer than ``ms``."""
        a = np.asarray(self.arrivals)
        a = a[(a >= t0) & (a <= t1)]
        d = np.diff(a) * 1000
        return [(round(float(a[i] - t0), 2), round(float(d[i]), 1)) for i in np.flatnonzero(d > ms)]

    def count_in(self, t0: float, t1: float) -> int:
        a = np.asarray(self.arrivals)
        return int(((a >= t0) & (a <= t1)).sum())


def attacker(code: str) -> subprocess.Popen[bytes]:
    return subprocess.Popen([sys.executable, "-c", code], env=env(),
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)


ATTACKS = {
    "subscription": "s.setsockopt(zmq.SUBSCRIBE, b'p' * (50 * 1024 * 1024))",
    "subscriptions": "for _ in range(200_000):\n    s.setsockopt(zmq.SUBSCRIBE, os.urandom(32))",
}
ATTACK_TEMPLATE = """
import os, sys, time, zmq
c = zmq.Context()
s = c.socket(zmq.SUB)
s.setsockopt(zmq.SNDHWM, 0)
s.setsockopt(zmq.LINGER, 0)
s.connect(sys.argv[1] if len(sys.argv) > 1 else {endpoint!r})
{attack}
print("sent", flush=True)
time.sleep(3600)
"""
CROWD = """
import sys, time, zmq
c = zmq.Context()
socks = []
for _ in range(1000):
    s = c.socket(zmq.SUB)
    s.setsockopt(zmq.LINGER, 0)
    s.setsockopt(zmq.RCVHWM, 10)
    s.setsockopt(zmq.SUBSCRIBE, b"pose")
    socks.append(s)
for s in socks:
    s.connect({endpoint!r})
print("connected", flush=True)
time.sleep(3600)
"""


def lateness_ms(w: Watcher, t0: float, t1: float) -> float:
    """Worst lateness of a pose's arrival against the ideal 60 Hz schedule fitted to its ``t``
    (arrival - t, relative to the best such offset in the window)."""
    a, t = np.asarray(w.arrivals), np.asarray(w.ts)
    sel = (a >= t0) & (a <= t1)
    if sel.sum() < 2:
        return float("nan")
    d = a[sel] - t[sel]
    return float((d - d.min()).max() * 1000)


def watched(workdir: Path, name: str, endpoint: str | None = None,
            model: Path | None = None) -> tuple[str, Daemon, Watcher]:
    """A daemon publishing on ``endpoint`` (default: a free loopback port) and a watcher that
    has received its first pose."""
    endpoint = endpoint or f"tcp://127.0.0.1:{free_port()}"
    d = Daemon(workdir, config_text([endpoint], model), name)
    d.wait_for("first_frame_published")
    w = Watcher(endpoint)
    w.wait_first()
    return endpoint, d, w


def probe_attack(name: str, workdir: Path, attack_s: float = 15.0) -> dict[str, Any]:
    endpoint, d, w = watched(workdir, name)
    t_warm = time.monotonic()
    time.sleep(5.0)  # warm; also the control window: gaps without any attack
    rss0 = rss_mb(d.proc.pid)
    t_attack = time.monotonic()
    code = CROWD.format(endpoint=endpoint) if name == "crowd" else \
        ATTACK_TEMPLATE.format(endpoint=endpoint, attack=ATTACKS[name])
    att = attacker(code)
    peak = rss0
    while time.monotonic() - t_attack < attack_s:
        peak = max(peak, rss_mb(d.proc.pid))
        time.sleep(0.1)
    rss1 = rss_mb(d.proc.pid)
    t_end = time.monotonic()
    seq_before_stop = len(w.seqs)
    stop_s = d.stop()  # while the attacker is still connected
    att.kill()
    att.wait()
    w.close()
    stopped = [e for e in d.events() if e.get("event") == "daemon_stopped"]
    dropped = [e for e in d.events() if e.get("event") == "subscriber_dropped"]
    s = stopped[-1] if stopped else {}
    return {
        "probe": name,
        "poses_during_attack": w.count_in(t_attack, t_end),
        "expected_poses": round((t_end - t_attack) * 60),
        "max_pose_gap_ms": round(w.max_gap_ms(t_attack, t_end), 1),
        "gaps_over_50ms (s after start, ms)": w.gaps_over(t_attack, t_end, 50),
        "control_max_pose_gap_ms (5 s before)": round(w.max_gap_ms(t_warm, t_attack), 1),
        "load_average_1min": round(os.getloadavg()[0], 2),
        "max_pose_lateness_ms": round(lateness_ms(w, t_attack, t_end), 1),
        "daemon_jitter_max_ms": s.get("jitter_max_ms"),
        "daemon_jitter_p99_ms": s.get("jitter_p99_ms"),
        "seq_gaps_at_watcher": w.seq_gaps(),
        "rss_before_mb": round(rss0, 1), "rss_peak_growth_mb": round(peak - rss0, 1),
        "rss_growth_after_mb": round(rss1 - rss0, 1),
        "sigterm_to_exit_s": round(stop_s, 3), "exit_status": d.proc.returncode,
        "subscriber_dropped_lines": len(dropped),
        "subscribers_dropped": s.get("subscribers_dropped"),
        "watcher_poses": seq_before_stop,
    }


def lag_model(path: Path) -> None:
    """The bundled model with a lag of 1,000,000 frames, saved with a valid content hash."""
    from wiimocapd.model.io import load_model, save_model

    header, arrays = load_model(MODEL, "wiimocapd.pose_model")
    header["lags"] = [0, 1_000_000]
    header["params"]["lags"] = [0, 1_000_000]
    save_model(path, arrays, header)


def serving(workdir: Path, endpoint: str, served: Path, name: str) -> tuple[Daemon, Watcher]:
    """A daemon serving a copy of the bundled model at ``served``, watched for 2 s."""
    shutil.copy(MODEL, served)
    _, d, w = watched(workdir, name, endpoint, served)
    time.sleep(2.0)
    return d, w


def probe_lag(workdir: Path) -> dict[str, Any]:
    bad = workdir / "lag.npz"
    lag_model(bad)
    port = free_port()
    endpoint = f"tcp://127.0.0.1:{port}"
    t0 = time.monotonic()
    start = subprocess.run([sys.executable, "-m", "wiimocapd", "run", "--simulate", "--model",
                            str(bad), "--pub", endpoint, "--seconds", "5"], cwd=ROOT, env=env(),
                           capture_output=True, text=True, timeout=120, check=False)
    start_s = time.monotonic() - t0
    served = workdir / "model.npz"
    d, w = serving(workdir, endpoint, served, "lag")
    shutil.copy(bad, served)
    t_hup = time.monotonic()
    d.proc.send_signal(signal.SIGHUP)
    failed = d.wait_for("reload_failed", 60)
    time.sleep(3.0)
    alive = d.proc.poll() is None
    t_end = time.monotonic()
    stop_s = d.stop()
    w.close()
    versions = set(w.versions)
    return {
        "probe": "lag",
        "start_exit_status": start.returncode,
        "start_stderr_lines": len(start.stderr.strip().splitlines()),
        "start_stderr": start.stderr.strip()[:300],
        "start_refused_after_s": round(start_s, 2),
        "sighup_alive_after": alive,
        "reload_failed_error": str(failed.get("error"))[:200],
        "poses_after_hup": w.count_in(t_hup, t_end),
        "expected_after_hup": round((t_end - t_hup) * 60),
        "seq_gaps_at_watcher": w.seq_gaps(),
        "joints_versions_seen": len(versions),
        "max_pose_gap_ms_during_reload": round(w.max_gap_ms(t_hup, t_end), 1),
        "sigterm_to_exit_s": round(stop_s, 3),
    }


def most_within(times: np.ndarray, span_s: float) -> int:
    """The most of ``times`` (in order) inside any window of ``span_s``."""
    x = np.sort(times)
    return int((np.searchsorted(x, x + span_s, side="right") - np.arange(len(x))).max()) \
        if len(x) else 0


def probe_stop(workdir: Path) -> dict[str, Any]:
    endpoint, d, w = watched(workdir, "stop")
    time.sleep(3.0)
    t_stop = time.monotonic()
    d.proc.send_signal(signal.SIGSTOP)
    time.sleep(2.0)
    d.proc.send_signal(signal.SIGCONT)
    t_cont = time.monotonic()
    time.sleep(3.0)
    t_end = time.monotonic()
    jumps = [e for e in d.events() if e.get("event") == "time_jump"]
    stop_s = d.stop()
    w.close()
    a = np.asarray(w.arrivals)
    after = a >= t_stop
    # most poses within 8 ms of each other after the pause began: as they arrived here (this
    # process's scheduling included), as the daemon published them (t_pub, wall clock) and
    # by their tick (t, the daemon's capture clock)
    most = most_within(a[after], 0.008)
    most_pub = most_within(np.asarray(w.t_pubs)[after], 0.008)
    most_tick = most_within(np.asarray(w.ts)[after], 0.008)
    flagged = [s for s, f in zip(w.seqs, w.flags, strict=True) if "time_jump" in f]
    return {
        "probe": "stop",
        "paused_s": round(t_cont - t_stop, 3),
        "most_poses_within_8ms_after_resume": most,
        "most_within_8ms_by_publish_time": most_pub,
        "most_within_8ms_by_tick_time": most_tick,
        "poses_in_first_100ms_after_resume": w.count_in(t_cont, t_cont + 0.1),
        "seq_gaps_at_watcher": w.seq_gaps(),
        "poses_flagged_time_jump": len(flagged),
        "time_jump_log_lines": len(jumps),
        "time_jump_s": jumps[0].get("jump_s") if jumps else None,
        "max_pose_gap_ms_after_resume": round(w.max_gap_ms(t_cont + 0.2, t_end), 1),
        "sigterm_to_exit_s": round(stop_s, 3),
    }


def probe_reload(workdir: Path) -> dict[str, Any]:
    port, port2 = free_port(), free_port()
    endpoint = f"tcp://127.0.0.1:{port}"
    served = workdir / "reload-model.npz"
    d, w = serving(workdir, endpoint, served, "reload")
    n0 = len(w.seqs)
    d.config_path.write_text(config_text([endpoint, f"tcp://127.0.0.1:{port2}"], served,
                                         "max_subscribers = 32\n"))
    t_hup = time.monotonic()
    d.proc.send_signal(signal.SIGHUP)
    d.wait_for("reloaded", 60)
    time.sleep(2.0)
    w2 = Watcher(f"tcp://127.0.0.1:{port2}")
    w2.wait_first(10)
    t_end = time.monotonic()
    stop_s = d.stop()
    w.close()
    w2.close()
    return {
        "probe": "reload",
        "seq_gaps_at_unchanged_endpoint": w.seq_gaps(n0 - 1 if n0 else 0),
        "poses_after_hup": w.count_in(t_hup, t_end),
        "expected_after_hup": round((t_end - t_hup) * 60),
        "max_pose_gap_ms_during_reload": round(w.max_gap_ms(t_hup, t_end), 1),
        "new_endpoint_serves": bool(w2.seqs),
        "sigterm_to_exit_s": round(stop_s, 3),
    }


def probe_early_hup(workdir: Path) -> dict[str, Any]:
    """SIGHUP every 0.25 s from the moment the process catches SIGHUP (``SigCgt`` in
    /proc/PID/status: ``wiimocapd.cli.main`` has started; before it, while the interpreter
    itself starts, only systemd's ``RestartForceExitStatus=SIGHUP`` helps) until the first
    pose; then: alive, reloaded. Also reports how long that unprotected window was."""
    port = free_port()
    endpoint = f"tcp://127.0.0.1:{port}"
    d = Daemon(workdir, config_text([endpoint]), "early")
    while d.proc.poll() is None and not catches_sighup(d.proc.pid):
        time.sleep(0.002)
        if time.monotonic() - d.started > 30:
            break
    window = time.monotonic() - d.started
    sent: list[float] = []
    while d.proc.poll() is None and not any(e.get("event") == "first_frame_published"
                                            for e in d.events()):
        d.proc.send_signal(signal.SIGHUP)
        sent.append(time.monotonic() - d.started)
        time.sleep(0.25)
        if time.monotonic() - d.started > 120:
            break
    status = d.proc.poll()
    if status is None:
        try:
            d.wait_for("reloaded", 60)
        except (RuntimeError, TimeoutError):
            pass
    time.sleep(1.0)
    evs = [e.get("event") for e in d.events()]
    status = d.proc.poll()
    stop_s = d.stop()
    return {
        "probe": "early-hup",
        "sighup_caught_after_start_s": round(window, 3),
        "sighups_sent": len(sent),
        "first_at_s": round(sent[0], 3) if sent else None,
        "last_at_s": round(sent[-1], 3) if sent else None,
        "came_up": "first_frame_published" in evs,
        "died_with": status,
        "reload_requested_during_start": "reload_requested_during_start" in evs,
        "reloads_done": evs.count("reloaded"),
        "sigterm_to_exit_s": round(stop_s, 3),
    }


def catches_sighup(pid: int) -> bool:
    """True once the process has a SIGHUP handler (bit 0 of SigCgt)."""
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                if line.startswith("SigCgt:"):
                    return bool(int(line.split()[1], 16) & 1)
    except OSError:
        pass
    return False


def probe_soak(workdir: Path, minutes: float) -> dict[str, Any]:
    endpoint, d, w = watched(workdir, "soak")
    t0 = time.monotonic()
    samples: list[tuple[float, float]] = []
    while time.monotonic() - t0 < minutes * 60:
        samples.append((time.monotonic() - t0, rss_mb(d.proc.pid)))
        time.sleep(10.0)
    samples.append((time.monotonic() - t0, rss_mb(d.proc.pid)))
    first, last = w.seqs[0], w.seqs[-1]
    received = len(w.seqs)
    stop_s = d.stop()
    w.close()
    s = np.asarray(samples)
    late = s[s[:, 0] >= 120.0]
    slope = float(np.polyfit(late[:, 0] / 60, late[:, 1], 1)[0]) if len(late) >= 3 else \
        float("nan")
    for t, r in samples[:: max(1, len(samples) // 12)]:
        print(f"    soak  t={t / 60:6.2f} min  RSS {r:7.1f} MB", flush=True)
    return {
        "probe": "soak", "minutes": round(s[-1, 0] / 60, 2),
        "rss_start_mb": round(s[0, 1], 1), "rss_at_2min_mb": round(late[0, 1], 1)
        if len(late) else None, "rss_end_mb": round(s[-1, 1], 1),
        "rss_growth_after_2min_mb_per_min": round(slope, 4),
        "poses_received": received, "poses_expected": last - first + 1,
        "poses_lost": (last - first + 1) - received,
        "sigterm_to_exit_s": round(stop_s, 3),
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("probes", nargs="*", metavar="PROBE",
                    help=f"probes to run: {', '.join(PROBES)}, soak (default: all but soak)")
    ap.add_argument("--soak-minutes", type=float, default=10.0)
    ap.add_argument("--attack-seconds", type=float, default=15.0)
    ap.add_argument("--json", metavar="FILE", help="also write every figure as JSON")
    ap.add_argument("--keep", metavar="DIR", help="keep the daemons' logs and files in DIR")
    ap.add_argument("--nice", type=int, default=0,
                    help="run the daemons at this nice level (e.g. -10 on a host busy with "
                         "other work: the probes measure the daemon, not the host's load)")
    args = ap.parse_args()
    unknown = [p for p in args.probes if p not in (*PROBES, "soak")]
    if unknown:
        ap.error(f"unknown probe(s) {', '.join(unknown)}; known: {', '.join(PROBES)}, soak")
    probes = args.probes or list(PROBES)
    Daemon.nice = args.nice
    print(f"host: {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f}, daemon nice "
          f"{args.nice}", flush=True)
    results = []
    with tempfile.TemporaryDirectory(prefix="bench-hostile-") as tmp:
        workdir = Path(args.keep or tmp)
        workdir.mkdir(parents=True, exist_ok=True)
        for name in probes:
            t = time.monotonic()
            if name in ("subscription", "subscriptions", "crowd"):
                r = probe_attack(name, workdir, args.attack_seconds)
            elif name == "lag":
                r = probe_lag(workdir)
            elif name == "stop":
                r = probe_stop(workdir)
            elif name == "reload":
                r = probe_reload(workdir)
            elif name == "early-hup":
                r = probe_early_hup(workdir)
            else:
                r = probe_soak(workdir, args.soak_minutes)
            r["probe_s"] = round(time.monotonic() - t, 1)
            results.append(r)
            print(f"{name}:", flush=True)
            for k, v in r.items():
                if k != "probe":
                    print(f"    {k:40s} {v}", flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
