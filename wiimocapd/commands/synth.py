"""Synthesise Wii Remote recordings from motion capture.

For each BVH clip, four simulated Wii Remotes with Nunchuks wear the virtual sensors of the
layout, go through the profile's error model and the real driver handshake, and every report is
written to CLIP.hid (hid-recorder format) with the 60 Hz ground truth as CLIP.gt.bvh. With
--strike the take gets a fist strike before and after it (in the poses and in the sensors), and
--offset-s X shifts the recording X seconds against the mocap, for testing `wiimocapd sync`.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from ..synthesis.profiles import PROFILES, get_profile
from ._common import progress_printer


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("clips", nargs="+", metavar="CLIP.bvh", help="mocap clips (any BVH skeleton)")
    p.add_argument("--out", required=True, metavar="DIR", help="output directory")
    p.add_argument("--profile", default="realistic", choices=sorted(PROFILES),
                   help="sensor and link error model (default: realistic)")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument("--strike", action="store_true",
                   help="add a fist strike before and after the take")
    p.add_argument("--offset-s", type=float, default=0.0, metavar="X",
                   help="recording time minus mocap time of every event (default 0)")


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from ..synthesis.strike import add_strikes
    from ..synthesis.synth import synthesize_session
    from ..synthesis.takes import load_take
    from ..skeleton.bvh import write_bvh
    from ..skeleton.jointset import pose_to_motion
    from ..skeleton.kinematics import motion_to_clip

    profile = get_profile(args.profile)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    report = progress_printer("synth")
    for i, path in enumerate(args.clips):
        report(i, len(args.clips), path)
        take = load_take(path)
        contacts: list[float] = []
        if args.strike:
            take, contacts = add_strikes(take)
        seed = int(np.random.SeedSequence([args.seed, i]).generate_state(1)[0])
        stem = Path(path).stem
        comments = (f"source: {Path(path).name} sha256 {take.sha256}",
                    f"profile: {profile.name} seed: {seed} offset_s: {args.offset_s}",
                    "ground truth: " + f"{stem}.gt.bvh (60 Hz, recording time = mocap time + "
                    "offset_s)")
        with open(out / f"{stem}.hid", "w") as f:
            result = synthesize_session(take, profile=profile, seed=seed,
                                        offset_s=args.offset_s, out=f, comments=comments)
        gt = pose_to_motion(take.pose, take.skeleton)
        write_bvh(motion_to_clip(gt, with_positions="auto"), out / f"{stem}.gt.bvh")
        meta = {"source": str(path), "sha256": take.sha256, "profile": profile.to_json(),
                "seed": seed, "offset_s": args.offset_s, "strike_contacts_s": contacts,
                "frames": len(result.frames), "reports": result.n_reports,
                "recording": f"{stem}.hid", "ground_truth": f"{stem}.gt.bvh"}
        (out / f"{stem}.json").write_text(json.dumps(meta, indent=2) + "\n")
    report(len(args.clips), len(args.clips), "")
    return 0
