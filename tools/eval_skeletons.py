"""One model, one motion, three skeletons (driven by tools/eval-skeletons; see its header)."""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from wiimocapd.cli import main as cli  # noqa: E402
from wiimocapd.synthesis.takes import load_take  # noqa: E402
from wiimocapd.skeleton.bvh import write_bvh  # noqa: E402
from wiimocapd.skeleton.kinematics import Motion, motion_to_clip  # noqa: E402
from wiimocapd.skeleton.retarget import load_target, motion_on_target  # noqa: E402

TARGETS = {"cmu-daz": "ZXY", "cmu-motionbuilder": "ZYX"}  # skeleton file, channel order


def retarget_clip(path: Path, name: str, order: str, out: Path) -> Path:
    """The clip's motion at 120 fps on a CMU skeleton, a T-pose prepended (as CMU files have)."""
    take = load_take(path, rate_hz=120.0)
    target = load_target(ROOT / "fixtures" / "skeletons" / f"{name}.bvh")
    m = motion_on_target(take.pose, target)
    rest = np.broadcast_to(m.skeleton.rest_rotations, (1, *m.skeleton.rest_rotations.shape))
    m = Motion(m.skeleton, m.frame_time_s, np.concatenate([m.root_position[:1], m.root_position]),
               np.concatenate([rest, m.local_rotations]))
    dst = out / f"{path.stem}.bvh"
    write_bvh(motion_to_clip(m, channel_order=order), dst)
    return dst


def run_quiet(args: list[str]) -> str:
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf), contextlib.redirect_stderr(io.StringIO()):
        rc = cli(args)
    if rc != 0:
        raise SystemExit(f"wiimocapd {' '.join(args[:3])} ... failed ({rc})")
    return buf.getvalue()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("clips", nargs="*", help="Bandai BVH clips (default: fixtures/mocap/*.bvh)")
    ap.add_argument("--model", help="model (default: the bundled one)")
    ap.add_argument("--work", default="/tmp/wiimocapd-eval-skeletons")
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--smooth", default="offline", choices=["offline", "causal", "none"])
    a = ap.parse_args()
    clips = [Path(c) for c in a.clips] or sorted((ROOT / "fixtures" / "mocap").glob("*.bvh"))
    work = Path(a.work)
    sets: dict[str, list[Path]] = {"bandai": clips}
    for name, order in TARGETS.items():
        d = work / "bvh" / name
        d.mkdir(parents=True, exist_ok=True)
        sets[name] = [retarget_clip(c, name, order, d) for c in clips]
    results = {}
    for name, paths in sets.items():
        syn = work / "synth" / name
        run_quiet(["synth", *map(str, paths), "--out", str(syn), "--seed", str(a.seed)])
        js = work / f"eval-{name}.json"
        run_quiet(["eval", *(["--model", a.model] if a.model else []),
                   "--bvh", *[str(syn / f"{p.stem}.gt.bvh") for p in paths],
                   "--hid", *[str(syn / f"{p.stem}.hid") for p in paths],
                   "--smooth", a.smooth, "--json", str(js)])
        results[name] = json.loads(js.read_text())
    names = list(results)
    print(f"model: {results['bandai']['model']} ({a.smooth}); angle error ° / position error cm "
          f"per skeleton (same motion, realistic sensors, seed {a.seed})")
    print(f"{'clip':<40} " + " ".join(f"{n:>19}" for n in names))
    rows = [r["clip"] for r in results["bandai"]["clips"]] + ["overall"]
    for i, clip in enumerate(rows):
        cells = []
        for n in names:
            r = results[n]["overall"] if clip == "overall" else results[n]["clips"][i]
            cells.append(f"{r['angle_err_deg']:8.2f} / {r['pos_err_cm']:6.2f} cm")
        print(f"{clip:<40} " + " ".join(f"{c:>19}" for c in cells))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
