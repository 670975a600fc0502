"""Figures of the mounting calibration (tools/eval-mounting --help).

Three synthesised sets of the same clips and seeds: ``nominal`` (``--calibration-poses``: the
training layout's straps, the realistic profile's ~5° mounting error, the calibration run),
``straps`` (``--strap-roll-deg R --strap-tilt-deg T --strap-slide F --calibration-poses``) and
``straps-raw`` (the same straps, no calibration poses). Every set is scored on the take's own
frames (``eval --score take``; the calibration prefix is synthetic still poses), and the
``straps`` recordings once more with ``--calibration none`` (the same frames, uncalibrated);
the calibrated sets also with eval's default scoring (from the moment the calibration took
effect, the move from the last pose into the take included).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

from wiimocapd.model.splits import TEST


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--clips", nargs="*", metavar="CLIP.bvh",
                   help="clips (default: the TEST split clips found in --mocap)")
    p.add_argument("--mocap", default="../shared/mocap", help="folder of the TEST split clips")
    p.add_argument("--work", required=True, help="folder for the recordings (reused)")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--roll", type=float, default=45.0)
    p.add_argument("--tilt", type=float, default=10.0)
    p.add_argument("--slide", type=float, default=0.3)
    p.add_argument("--model", help="model (default: the bundled one)")
    args = p.parse_args(argv)
    clips = args.clips or [str(Path(args.mocap) / f"{n}.bvh") for n in TEST
                           if (Path(args.mocap) / f"{n}.bvh").is_file()]
    if not clips:
        p.error("no clips")
    work = Path(args.work)
    straps = ["--strap-roll-deg", str(args.roll), "--strap-tilt-deg", str(args.tilt),
              "--strap-slide", str(args.slide)]
    sets = {"nominal": ["--calibration-poses"], "straps": [*straps, "--calibration-poses"],
            "straps-raw": straps}
    exe = [sys.executable, "-m", "wiimocapd"]
    for name, flags in sets.items():
        out = work / name
        if not all((out / f"{Path(c).stem}.hid").is_file() for c in clips):
            subprocess.run([*exe, "synth", *clips, "--out", str(out), "--seed", str(args.seed),
                            *flags], check=True)
    model = ["--model", args.model] if args.model else []
    runs = [("nominal, calibrated", "nominal", []),
            ("straps, calibrated", "straps", []),
            ("straps, calibration poses ignored", "straps", ["--calibration", "none"]),
            ("straps, no calibration poses", "straps-raw", []),
            # eval's default scoring: from the moment the calibration took effect, so the
            # move from the second pose into the take is scored too
            ("nominal, calibrated, from calibration", "nominal", ["--score",
                                                                   "after-calibration"]),
            ("straps, calibrated, from calibration", "straps", ["--score",
                                                                 "after-calibration"])]
    table = {}
    for label, name, extra in runs:
        hid = [str(work / name / f"{Path(c).stem}.hid") for c in clips]
        gt = [str(work / name / f"{Path(c).stem}.gt.bvh") for c in clips]
        for smooth in ("offline", "causal"):
            js = work / f"{name}{''.join(extra)}.{smooth}.json"
            score = [] if "--score" in extra else ["--score", "take"]
            subprocess.run([*exe, "eval", *model, "--bvh", *gt, "--hid", *hid, *score,
                            "--smooth", smooth, "--json", str(js), *extra],
                           check=True, stdout=subprocess.DEVNULL)
            table[(label, smooth)] = json.loads(js.read_text())["overall"]["angle_err_deg"]
    print(f"{len(clips)} clips, straps roll ±{args.roll:g}°, tilt ≤{args.tilt:g}°, slide "
          f"±{args.slide:g}; mean joint-angle error (°) on the take frames")
    print(f"{'':40} {'offline':>8} {'causal':>8}")
    for label, _, _ in runs:
        print(f"{label:40} {table[(label, 'offline')]:8.2f} {table[(label, 'causal')]:8.2f}")
    for suffix in ("", ", from calibration"):
        for smooth in ("offline", "causal"):
            d = table[("straps, calibrated" + suffix, smooth)] - table[
                ("nominal, calibrated" + suffix, smooth)]
            print(f"calibrated straps - nominal{suffix} ({smooth}): {d:+.2f}°")
    return 0


if __name__ == "__main__":
    sys.exit(main())
