"""Build the bundled default model (driven by tools/build-default-model; see its header)."""

from __future__ import annotations

import argparse
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from wiimocapd.commands._common import progress_printer  # noqa: E402
from wiimocapd.training.recipes import RECIPES, train_recipe, training_database  # noqa: E402

DEMO = "dataset-1_walk_happy_001"
MODEL_LICENSE = ("CC BY-NC 4.0 (non-commercial): trained on the Bandai-Namco-Research-"
                 "Motiondataset, (c) 2022 Bandai Namco Research Inc. (arXiv:2306.08861)")


def default_mocap() -> list[str]:
    """Where `wiimocapd mocap fetch` puts the clips by default."""
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return [os.path.join(base, "wiimocapd", "mocap")]


def peak_rss_mib() -> tuple[float, float]:
    """Peak resident memory of this process and of the largest finished child, MiB."""
    own = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    kids = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
    return own, kids


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--mocap", nargs="+", metavar="DIR", default=None,
                    help="folders of BVH clips, all of which are trained on (default: the "
                         "folder `wiimocapd mocap fetch` writes)")
    ap.add_argument("--recipe", default="full", choices=sorted(RECIPES))
    ap.add_argument("--out", default=str(ROOT / "wiimocapd" / "data" / "default-model.npz"))
    ap.add_argument("--cache", default=None, metavar="DIR",
                    help="synthesised-clip cache (default: ~/.cache/wiimocapd/clips)")
    ap.add_argument("--jobs", type=int, default=os.cpu_count() or 1,
                    help="synthesis worker processes (default: one per core)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--demo", action="store_true",
                    help="also rebuild fixtures/demo.hid and demo.gt.bvh from fixtures/mocap")
    a = ap.parse_args()
    folders = a.mocap or default_mocap()
    paths: dict[str, Path] = {}
    for folder in folders:
        found = sorted(Path(folder).glob("*.bvh"))
        if not found:
            print(f"build-default-model: no *.bvh clips in {folder} (get them with "
                  f"`wiimocapd mocap fetch`, or give --mocap)", file=sys.stderr)
            return 2
        for p in found:
            paths.setdefault(p.name, p)
    clips = sorted(paths.values(), key=lambda p: p.name)
    cache = a.cache or str(Path(default_mocap()[0]).parent / "clips")
    recipe = RECIPES[a.recipe]
    t0 = time.monotonic()
    db = training_database(clips, recipe, seed=a.seed, cache=cache, jobs=a.jobs,
                           progress=progress_printer("database"))
    t_db = time.monotonic() - t0
    model = train_recipe(db, recipe, seed=a.seed, progress=progress_printer("train"))
    model.header["license"] = MODEL_LICENSE
    out = Path(a.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    model.save(out)
    t_all = time.monotonic() - t0
    own, kids = peak_rss_mib()
    print(f"{out}: {recipe.name} recipe, {model.header['method']} on {db.n_frames} frames of "
          f"{len(db.clips)} clip variants ({len(clips)} clips); database {t_db:.0f} s, "
          f"total {t_all:.0f} s; peak RSS {own:.0f} MiB (largest worker {kids:.0f} MiB)")
    if a.demo:
        exe = [sys.executable, "-m", "wiimocapd"]
        with tempfile.TemporaryDirectory() as tmp:
            subprocess.run([*exe, "synth", str(ROOT / "fixtures" / "mocap" / f"{DEMO}.bvh"),
                            "--out", tmp, "--profile", "realistic", "--seed", "7"], check=True,
                           stdout=subprocess.DEVNULL)
            for suffix in (".hid", ".gt.bvh"):
                os.replace(Path(tmp) / f"{DEMO}{suffix}",
                           ROOT / "fixtures" / f"demo{suffix}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
