"""Build a synchronised (sensor frame, pose) database from mocap clips.

Without --hid, sensors are synthesised for every clip by the simulated controllers (profile and
seed as given). With --hid, each recording is paired with the BVH clip in the same position and
aligned by the fist strikes. Output: .npz arrays with a JSON header (no pickle).
"""

from __future__ import annotations

import argparse

from ..synthesis.profiles import PROFILES
from ._common import progress_printer


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--bvh", nargs="+", required=True, metavar="CLIP.bvh", help="mocap clips")
    p.add_argument("--hid", nargs="+", metavar="REC.hid",
                   help="real recordings, one per clip in the same order")
    p.add_argument("--out", required=True, metavar="DB.npz", help="output database")
    p.add_argument("--profile", default="realistic", choices=sorted(PROFILES))
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--mirror", action="store_true",
                   help="mirror every clip left-right before synthesis (augmentation)")
    p.add_argument("--speed", type=float, default=1.0, metavar="F",
                   help="play every clip F times faster before synthesis (tempo augmentation)")


def run(args: argparse.Namespace) -> int:
    from ..training.dataset import build_from_bvh, build_from_recordings

    report = progress_printer("database")
    if args.hid:
        db = build_from_recordings(args.bvh, args.hid, progress=report)
    else:
        db = build_from_bvh(args.bvh, profile=args.profile, seed=args.seed, progress=report,
                            mirror=args.mirror, speed=args.speed)
    db.save(args.out)
    print(f"{args.out}: {db.n_frames} frames from {len(db.clips)} clips, "
          f"{len(db.layout)} sensors, {db.skeleton.n_joints} joints")
    return 0
