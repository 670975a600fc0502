"""Synthesise Wii Remote recordings from motion capture.

For each BVH clip, four simulated Wii Remotes with Nunchuks wear the virtual sensors of the
layout, go through the profile's error model and the real driver handshake, and every report is
written to CLIP.hid (hid-recorder format) with the 60 Hz ground truth as CLIP.gt.bvh. With
--strike the take gets a fist strike before and after it (in the poses and in the sensors), and
--offset-s X shifts the recording X seconds against the mocap, for testing `wiimocapd sync`.
--strap-roll-deg, --strap-tilt-deg and --strap-slide put each strap off its nominal place (drawn
per sensor), and --calibration-poses puts the mounting calibration before the take: A+B held on
one remote, then the guided still poses, in the poses, the sensors and the buttons.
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
    p.add_argument("--strap-roll-deg", type=float, default=0.0, metavar="R",
                   help="roll each strap about its bone by U(-R, R) degrees (default 0)")
    p.add_argument("--strap-tilt-deg", type=float, default=0.0, metavar="T",
                   help="tilt each strap off its bone by U(0, T) degrees (default 0)")
    p.add_argument("--strap-slide", type=float, default=0.0, metavar="F",
                   help="move each strap along its bone by U(-F, F) of the bone's length")
    p.add_argument("--calibration-poses", action="store_true",
                   help="precede the take by the mounting calibration (A+B held, still poses)")


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from ..errors import ConfigError
    from ..synthesis.calibration_poses import add_calibration_poses
    from ..layout import DEFAULT_LAYOUT
    from ..synthesis.straps import draw_straps
    from ..synthesis.strike import add_strikes
    from ..synthesis.synth import synthesize_session
    from ..synthesis.takes import load_take
    from ..skeleton.bvh import write_bvh
    from ..skeleton.jointset import pose_to_motion
    from ..skeleton.kinematics import motion_to_clip

    for flag, value, hi in (("--strap-roll-deg", args.strap_roll_deg, 180.0),
                            ("--strap-tilt-deg", args.strap_tilt_deg, 90.0),
                            ("--strap-slide", args.strap_slide, 0.9)):
        if not 0.0 <= value <= hi:
            raise ConfigError(f"{flag}: expected 0..{hi:g}, got {value:g}")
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
        script = None
        if args.calibration_poses:
            take, script = add_calibration_poses(take, DEFAULT_LAYOUT,
                                                 np.random.default_rng([seed, 3]))
            contacts = [c + script.prefix_s for c in contacts]
        straps = None
        if args.strap_roll_deg or args.strap_tilt_deg or args.strap_slide:
            straps = draw_straps(DEFAULT_LAYOUT, np.random.default_rng([seed, 2]),
                                 args.strap_roll_deg, args.strap_tilt_deg, args.strap_slide)
        comments = (f"source: {Path(path).name} sha256 {take.sha256}",
                    f"profile: {profile.name} seed: {seed} offset_s: {args.offset_s}",
                    f"straps: roll {args.strap_roll_deg:g} deg, tilt {args.strap_tilt_deg:g} "
                    f"deg, slide {args.strap_slide:g}; calibration poses: "
                    + (f"A+B on slot {script.slot}, take from {script.prefix_s:.3f} s"
                       if script else "none"),
                    "ground truth: " + f"{stem}.gt.bvh (60 Hz, recording time = mocap time + "
                    "offset_s)")
        with open(out / f"{stem}.hid", "w") as f:
            result = synthesize_session(take, profile=profile, seed=seed,
                                        offset_s=args.offset_s, out=f, comments=comments,
                                        straps=straps,
                                        buttons=script.buttons_at if script else None)
        gt = pose_to_motion(take.pose, take.skeleton)
        write_bvh(motion_to_clip(gt, with_positions="auto"), out / f"{stem}.gt.bvh")
        meta = {"source": str(path), "sha256": take.sha256, "profile": profile.to_json(),
                "seed": seed, "offset_s": args.offset_s, "strike_contacts_s": contacts,
                "frames": len(result.frames), "reports": result.n_reports,
                "straps": None if straps is None else {
                    "roll_deg": args.strap_roll_deg, "tilt_deg": args.strap_tilt_deg,
                    "slide": args.strap_slide, **straps.to_json()},
                "calibration_poses": None if script is None else {
                    "slot": script.slot, "press_s": [script.press_from_s, script.press_to_s],
                    "take_from_s": script.prefix_s},
                "recording": f"{stem}.hid", "ground_truth": f"{stem}.gt.bvh"}
        (out / f"{stem}.json").write_text(json.dumps(meta, indent=2) + "\n")
    report(len(args.clips), len(args.clips), "")
    return 0
