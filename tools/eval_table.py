"""Held-out evaluation of every pose model (driven by tools/eval-table; see its header)."""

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

from wiimocapd.model.splits import split_paths  # noqa: E402

SIX = "forearm_l,upperarm_l,forearm_r,upperarm_r,shin_l,thigh_l"  # right-leg controller missing
FOUR = "forearm_l,forearm_r,shin_l,shin_r"  # the four Wii Remotes, no Nunchuks
DROP6 = "shin_r,thigh_r"
DROP4 = "upperarm_l,upperarm_r,thigh_l,thigh_r"

TEMPO = (0.8, 1.25)  # tempo augmentation: the training clips also played this many times faster

# (row label, method[+mirror][+tempo], --sensors for training, --drop-sensors at eval, --smooth,
#  --param overrides)
DEFAULT = "limbheads+mirror+tempo"
ROWS = [
    ("default: limbheads + mirrored + tempo-varied clips", DEFAULT, None, None, "offline", ()),
    ("default, causal (live)", DEFAULT, None, None, "causal", ()),
    ("default trained with MSE instead of the joint loss", DEFAULT, None, None, "offline",
     ("loss=mse",)),
    ("limbheads + mirrored clips (no tempo variants)", "limbheads+mirror", None, None,
     "offline", ()),
    ("limbheads, no augmentation", "limbheads", None, None, "offline", ()),
    ("limbnet (global ensemble only)", "limbnet", None, None, "offline", ()),
    ("xie2008", "xie2008", None, None, "offline", ()),
    ("xie2008, causal (live)", "xie2008", None, None, "causal", ()),
    ("mean pose", "mean", None, None, "offline", ()),
    ("ridge", "ridge", None, None, "offline", ()),
    ("knn", "knn", None, None, "offline", ()),
    ("default, 6 sensors (trained on 6)", DEFAULT, SIX, None, "offline", ()),
    ("default, 4 sensors (trained on 4)", DEFAULT, FOUR, None, "offline", ()),
    ("default 8-sensor model, right-leg controller dropped at run time", DEFAULT, None, DROP6,
     "offline", ()),
    ("default 8-sensor model, Nunchuks dropped at run time", DEFAULT, None, DROP4, "offline",
     ()),
    ("xie2008 + mirrored clips", "xie2008+mirror", None, None, "offline", ()),
    ("xie2008 + mirrored + tempo-varied clips", "xie2008+mirror+tempo", None, None, "offline",
     ()),
    ("xie2008, 6 sensors (trained on 6)", "xie2008", SIX, None, "offline", ()),
    ("xie2008, 4 sensors (trained on 4)", "xie2008", FOUR, None, "offline", ()),
]


def sh(cmd: list[str], log: Path) -> None:
    print("+ " + " ".join(cmd[:6]) + (" ..." if len(cmd) > 6 else ""), file=sys.stderr,
          flush=True)
    with open(log, "a") as f:
        subprocess.run(cmd, check=True, stdout=f, stderr=subprocess.STDOUT)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--mocap", default=str(ROOT.parent / "shared" / "mocap"))
    ap.add_argument("--work", default="/tmp/wiimocapd-eval-table")
    ap.add_argument("--profile", default="realistic")
    ap.add_argument("--seed", type=int, default=0, help="training database seed")
    ap.add_argument("--test-seed", type=int, default=1234, help="held-out recordings seed")
    ap.add_argument("--quick", action="store_true", help="only the 8-sensor rows")
    ap.add_argument("--rows", type=int, nargs="+", metavar="I",
                    help="only these rows (0-based indices into ROWS); the xie2008 row is "
                         "always added as the reference")
    a = ap.parse_args()
    work = Path(a.work)
    work.mkdir(parents=True, exist_ok=True)
    log = work / "log.txt"
    exe = [sys.executable, "-m", "wiimocapd"]
    sp = split_paths(a.mocap)
    timings: dict[str, float] = {}
    test = work / f"test_{a.profile}_{a.test_seed}"
    if not test.exists():
        sh([*exe, "synth", *map(str, sp["test"]), "--out", str(test), "--profile", a.profile,
            "--seed", str(a.test_seed)], log)
    gts = [str(test / f"{p.stem}.gt.bvh") for p in sp["test"]]
    hids = [str(test / f"{p.stem}.hid") for p in sp["test"]]
    rows = ROWS if not a.quick else [r for r in ROWS if r[2] is None and r[3] is None]
    if a.rows:
        rows = [r for i, r in enumerate(ROWS) if i in a.rows or r[0] == "xie2008"]
    results = []

    def database(kind: str) -> list[str]:
        """Training databases of one augmentation: plain, mirror, or the tempo variants."""
        extra = {"plain": [[]], "mirror": [["--mirror"]],
                 "tempo": [["--speed", str(v)] for v in TEMPO]}[kind]
        out = []
        for flags in extra:
            name = "_".join([f"train_{a.profile}_{a.seed}", *[f.strip("-") for f in flags]])
            path = work / f"{name}.npz"
            if not path.exists():
                t = time.monotonic()
                sh([*exe, "database", "--bvh", *map(str, sp["train"]), "--out", str(path),
                    "--profile", a.profile, "--seed", str(a.seed), *flags], log)
                timings[f"database {name}"] = time.monotonic() - t
            out.append(str(path))
        return out

    for label, method, sensors, drop, smooth, params in rows:
        base, *augs = method.split("+")
        tag = "_".join([base, *augs] + ([str(len(sensors.split(",")))] if sensors else [])
                       + [p.replace("=", "-") for p in params])
        model = work / f"{tag}.npz"
        if not model.exists():
            t = time.monotonic()
            dbs = [p for kind in ["plain", *augs] for p in database(kind)]
            cmd = [*exe, "train", "--database", *dbs, "--method", base, "--out", str(model),
                   "--seed", "0"]
            if sensors:
                cmd += ["--sensors", sensors]
            for p in params:
                cmd += ["--param", p]
            sh(cmd, log)
            timings[f"train {tag}"] = time.monotonic() - t
        out = work / f"eval_{tag}_{smooth}_{(drop or 'none').replace(',', '-')}.json"
        if not out.exists():
            cmd = [*exe, "eval", "--model", str(model), "--bvh", *gts, "--hid", *hids,
                   "--json", str(out), "--smooth", smooth]
            if drop:
                cmd += ["--drop-sensors", drop]
            sh(cmd, log)
        results.append((label, json.loads(out.read_text())))
    (work / "timings.json").write_text(json.dumps(timings, indent=2))
    ref = next(r["overall"]["angle_err_deg"] for lbl, r in results if lbl == "xie2008")
    keys = ["frames", "angle_err_deg", "rms_eq4_rad", "pos_err_cm", "jitter_ratio", "lag_ms",
            "predict_ms_p50", "predict_ms_p99"]
    print(f"Held-out: {len(hids)} whole clips ({a.profile} profile, recordings synthesised with "
          f"seed {a.test_seed}); training: {len(sp['train'])} clips (seed {a.seed}).\n")
    print("| model | sensors | " + " | ".join(keys) + " | vs xie2008 |")
    print("|---|---|" + "---|" * (len(keys) + 1))
    for label, r in results:
        o = r["overall"]
        n = len(r["used_sensors"]) - len(r["dropped_sensors"])
        cells = [f"{o[k]:.0f}" if k in ("frames", "lag_ms") else
                 (f"{o[k]:.3f}" if k in ("rms_eq4_rad", "predict_ms_p50", "predict_ms_p99")
                  else f"{o[k]:.2f}") for k in keys]
        gain = 100.0 * (1.0 - o["angle_err_deg"] / ref)
        print(f"| {label} | {n} | " + " | ".join(cells) + f" | {gain:+.1f} % |")
    per = {lbl: {c["clip"]: c["angle_err_deg"] for c in r["clips"]} for lbl, r in results}
    main_rows = [lbl for lbl in (ROWS[0][0], ROWS[3][0], ROWS[4][0], ROWS[5][0],
                                 "xie2008", "knn", "ridge", "mean pose")
                 if lbl in per]
    print("\nPer clip, angle_err_deg (offline):\n")
    print("| clip | " + " | ".join(main_rows) + " |")
    print("|---|" + "---|" * len(main_rows))
    for clip in per[main_rows[0]]:
        print(f"| {clip} | " + " | ".join(f"{per[m][clip]:.2f}" for m in main_rows) + " |")
    return 0


if __name__ == "__main__":
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    sys.exit(main())
