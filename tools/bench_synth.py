"""Benchmark virtual-sensor synthesis and database building over the shared mocap.

Prints synthesis speed (mocap frames/s and Wii Remote reports/s, through the simulated
controllers and the real capture pipeline) and the database build time for all clips, and checks
that every synthesised recording replays through capture at 60 Hz with no lost frames.
"""

from __future__ import annotations

import argparse
import io
import sys
import time
from pathlib import Path

import numpy as np

from wiimocapd.training.dataset import build_from_bvh
from wiimocapd.synthesis.profiles import get_profile
from wiimocapd.synthesis.sync_take import replay_frames
from wiimocapd.synthesis.synth import synthesize_session
from wiimocapd.synthesis.takes import load_take
from wiimocapd.transports.recording import parse_recording


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--mocap", default=str(Path(__file__).resolve().parents[1].parent / "shared"
                                            / "mocap"), help="folder of BVH clips")
    ap.add_argument("--profile", default="realistic")
    ap.add_argument("--limit", type=int, default=0, help="only the first N clips")
    args = ap.parse_args(argv)
    clips = sorted(Path(args.mocap).glob("*.bvh"))
    if args.limit:
        clips = clips[: args.limit]
    if not clips:
        print(f"no BVH clips in {args.mocap}", file=sys.stderr)
        return 1
    profile = get_profile(args.profile)
    t_load = t_synth = t_replay = 0.0
    n_frames = n_reports = 0
    worst_fresh, lost_ticks, bad = 1.0, 0, []
    for i, path in enumerate(clips):
        t0 = time.perf_counter()
        take = load_take(path)
        t1 = time.perf_counter()
        buf = io.StringIO()
        result = synthesize_session(take, profile=profile, seed=i, offset_s=0.25, out=buf)
        t2 = time.perf_counter()
        frames = replay_frames(parse_recording(buf.getvalue().splitlines(), path.name))
        t3 = time.perf_counter()
        t_load, t_synth, t_replay = t_load + t1 - t0, t_synth + t2 - t1, t_replay + t3 - t2
        n_frames += take.n_frames
        n_reports += result.n_reports
        ts = np.array([f.t for f in frames])
        expected = int(np.floor((take.times[-1] + 0.25 + 0.2) * 60 + 1e-9))
        ticks_ok = len(frames) == expected and np.allclose(np.diff(ts), 1 / 60)
        lost_ticks += abs(len(frames) - expected)
        fresh = np.stack([f.fresh for f in frames])[30:].mean()
        worst_fresh = min(worst_fresh, float(fresh))
        if not ticks_ok:
            bad.append(path.name)
        print(f"{i + 1:2d}/{len(clips)} {path.name:50s} {take.n_frames:5d} frames "
              f"{len(frames):5d} ticks fresh {fresh:.3f}", file=sys.stderr)
    print()
    print("| clips | mocap frames (60 Hz) | reports | load s | synth s | replay s |")
    print("|---|---|---|---|---|---|")
    print(f"| {len(clips)} | {n_frames} | {n_reports} | {t_load:.1f} | {t_synth:.1f} | "
          f"{t_replay:.1f} |")
    print()
    print(f"synthesis speed: {n_frames / t_synth:,.0f} mocap frames/s, "
          f"{n_reports / t_synth:,.0f} Wii Remote reports/s (4 controllers, profile "
          f"{profile.name}, handshake + capture included)")
    print(f"replay through capture: {n_frames / t_replay:,.0f} frames/s")
    print(f"recordings with a wrong tick count: {len(bad)} {bad}; lost ticks: {lost_ticks}; "
          f"worst fresh fraction {worst_fresh:.3f} (profile loss {profile.loss:.0%}, "
          f"stalls {profile.burst_rate_hz}/s x {profile.burst_stall_s * 1000:.0f} ms)")
    t0 = time.perf_counter()
    db = build_from_bvh(clips, profile=profile.name, seed=0)
    t_db = time.perf_counter() - t0
    print(f"database build ({len(clips)} clips, {db.n_frames} pairs): {t_db:.1f} s")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
