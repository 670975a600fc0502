"""Held-out comparison of the training recipes on the whole motion set (driven by
tools/eval-large; see its header)."""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from wiimocapd.commands._common import progress_printer  # noqa: E402
from wiimocapd.training.fit import train_model  # noqa: E402
from wiimocapd.model.splits import TEST_STYLES, large_split_paths  # noqa: E402
from wiimocapd.training.recipes import FULL, QUICK, Recipe, train_recipe, training_database  # noqa: E402

# (label, model tag, smoothing)
ROWS = [
    ("all clips, full recipe (what ships)", "full", "offline"),
    ("all clips, full recipe, live (causal)", "full", "causal"),
    ("60-clip set, quick recipe (the previous default)", "quick", "offline"),
    ("60-clip set, quick recipe, live (causal)", "quick", "causal"),
    ("xie2008 on the 60-clip set", "xie2008", "offline"),
    ("xie2008 on the 60-clip set, live (causal)", "xie2008", "causal"),
    ("knn on the 60-clip set", "knn", "offline"),
    ("knn on the 60-clip set, live (causal)", "knn", "causal"),
]
KEYS = ["angle_err_deg", "rms_eq4_rad", "pos_err_cm", "jitter_ratio", "lag_ms"]


def held_out_recordings(clips: list[Path], work: Path, seed: int) -> Path:
    """The folder of the scored held-out clips' recordings (realistic profile, ``seed``) and
    their ground truth in ``work``, synthesised the first time."""
    test = work / f"test_{seed}"
    if not test.exists():
        tmp = work / f".test_{seed}.tmp"
        subprocess.run([sys.executable, "-m", "wiimocapd", "synth", *map(str, clips), "--out",
                        str(tmp), "--profile", "realistic", "--seed", str(seed)], check=True,
                       stdout=subprocess.DEVNULL)
        tmp.rename(test)
    return test


def group_of(name: str) -> str:
    """Which held-out question a clip asks: a new style, or a new take of a known style."""
    dataset, _content, style, _take = name.split("_")
    kind = "new style" if style in TEST_STYLES.get(dataset, ()) else "new take"
    return f"{dataset}, {kind}"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--mocap", nargs="+", required=True, metavar="DIR",
                    help="clip folders: the 60-clip set first (e.g. ../shared/mocap), then "
                         "the rest (a `wiimocapd mocap fetch` folder)")
    ap.add_argument("--work", default="/tmp/wiimocapd-eval-large")
    ap.add_argument("--cache", default=None, help="synthesised-clip cache (default: WORK/clips)")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--test-seed", type=int, default=1234)
    ap.add_argument("--models", default="full,quick,xie2008,knn",
                    help="which models to train and score (comma-separated tags)")
    a = ap.parse_args()
    work = Path(a.work)
    work.mkdir(parents=True, exist_ok=True)
    cache = a.cache or str(work / "clips")
    sp = large_split_paths(a.mocap)
    quick_dir = Path(a.mocap[0]).resolve()
    quick_train = [p for p in sp["train"] if p.parent.resolve() == quick_dir]
    print(f"split: {len(sp['train'])} training clips ({len(quick_train)} of them in "
          f"{a.mocap[0]}), {len(sp['test'])} held out, {len(sp['test_eval'])} scored",
          file=sys.stderr)
    exe = [sys.executable, "-m", "wiimocapd"]
    log = work / "log.txt"
    timings: dict[str, float] = {}
    test = held_out_recordings(sp["test_eval"], work, a.test_seed)
    gts = [str(test / f"{p.stem}.gt.bvh") for p in sp["test_eval"]]
    hids = [str(test / f"{p.stem}.hid") for p in sp["test_eval"]]
    tags = [t.strip() for t in a.models.split(",") if t.strip()]
    for tag in tags:
        model = work / f"{tag}.npz"
        if model.exists():
            continue
        t = time.monotonic()
        if tag in ("full", "quick"):
            recipe = FULL if tag == "full" else QUICK
            paths = sp["train"] if tag == "full" else quick_train
            db = training_database(paths, recipe, cache=cache, jobs=a.jobs,
                                   progress=progress_printer(f"database {tag}"))
            m = train_recipe(db, recipe, progress=progress_printer(f"train {tag}"))
        else:
            db = training_database(quick_train, Recipe("plain", mirror=False, speeds=()),
                                   cache=cache, jobs=a.jobs)
            m = train_model(db, tag, progress=progress_printer(f"train {tag}"))
        m.save(model)
        timings[tag] = time.monotonic() - t
        print(f"{tag}: {db.n_frames} frames of {len(db.clips)} clip variants, "
              f"{timings[tag]:.0f} s", file=sys.stderr)
    results = []
    for label, tag, smooth in ROWS:
        if tag not in tags:
            continue
        out = work / f"eval_{tag}_{smooth}.json"
        if not out.exists():
            with open(log, "a") as f:
                subprocess.run([*exe, "eval", "--model", str(work / f"{tag}.npz"), "--bvh",
                                *gts, "--hid", *hids, "--json", str(out), "--smooth", smooth],
                               check=True, stdout=f, stderr=subprocess.STDOUT)
        results.append((label, json.loads(out.read_text())))
    (work / "timings.json").write_text(json.dumps(timings, indent=2))
    groups = sorted({group_of(p.stem) for p in sp["test_eval"]})
    styles = ", ".join(f"{k} {'/'.join(v)}" for k, v in TEST_STYLES.items())
    print(f"Held out: {len(hids)} whole clips scored of {len(sp['test'])} held out (styles "
          f"{styles} never trained on, and whole takes); realistic profile, recordings seed "
          f"{a.test_seed}. angle_err_deg etc. over all scored frames; then the angle error "
          f"per held-out group and their mean.\n")
    print("| model | " + " | ".join(KEYS) + " | " + " | ".join(groups) + " | group mean |")
    print("|---|" + "---|" * (len(KEYS) + len(groups) + 1))
    for label, r in results:
        o = r["overall"]
        cells = [f"{o[k]:.0f}" if k == "lag_ms" and o[k] == o[k] else
                 (f"{o[k]:.3f}" if k == "rms_eq4_rad" else f"{o[k]:.2f}") for k in KEYS]
        per = []
        for g in groups:
            cs = [c for c in r["clips"] if group_of(c["clip"]) == g]
            fr = sum(c["frames"] for c in cs)
            per.append(sum(c["angle_err_deg"] * c["frames"] for c in cs) / fr)
        print(f"| {label} | " + " | ".join(cells) + " | "
              + " | ".join(f"{v:.2f}" for v in per) + f" | {sum(per) / len(per):.2f} |")
    return 0


if __name__ == "__main__":
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    sys.exit(main())
