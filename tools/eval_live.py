"""The live trade-off (lead × causal cutoff → error, jitter, lag) on the held-out split
(driven by tools/eval-live; see its header)."""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from eval_large import held_out_recordings  # noqa: E402  (the same held-out recordings)
from wiimocapd.commands._common import progress_printer  # noqa: E402
from wiimocapd.commands.evaluate import ScoredPair, prepare_pair  # noqa: E402
from wiimocapd.model.metrics import summarise  # noqa: E402
from wiimocapd.model.runtime import load_pose_model  # noqa: E402
from wiimocapd.model.splits import large_split_paths  # noqa: E402
from wiimocapd.training.recipes import FULL, train_recipe, training_database  # noqa: E402


def floats(text: str) -> list[float]:
    return [float(v) for v in text.split(",") if v.strip()]


def ints(text: str) -> list[int]:
    return [int(v) for v in text.split(",") if v.strip()]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--mocap", nargs="+", required=True, metavar="DIR",
                    help="clip folders, as for tools/eval-large (the 60-clip set first)")
    ap.add_argument("--work", default="/tmp/wiimocapd-eval-live",
                    help="work folder: held-out recordings (test_SEED, shared with "
                         "tools/eval-large's) and the models trained here")
    ap.add_argument("--cache", default=None, help="synthesised-clip cache (default: WORK/clips)")
    ap.add_argument("--model", nargs="*", default=[], metavar="MODEL.npz",
                    help="models to score (their own lead; every cutoff of --cutoffs)")
    ap.add_argument("--train-leads", type=ints, default=[], metavar="K,K,...",
                    help="also train the full recipe with these leads (frames), reduced")
    ap.add_argument("--steps", type=int, default=8000, help="optimiser steps per network")
    ap.add_argument("--nets", type=int, default=1, help="global networks")
    ap.add_argument("--limb-nets", type=int, default=1, help="networks per limb")
    ap.add_argument("--cutoffs", type=floats, default=floats("0,3,3.5,4,4.5,5"),
                    metavar="HZ,HZ,...", help="causal Butterworth cutoffs (0: unfiltered)")
    ap.add_argument("--test-seed", type=int, default=1234)
    a = ap.parse_args()
    work = Path(a.work)
    work.mkdir(parents=True, exist_ok=True)
    sp = large_split_paths(a.mocap)
    test = held_out_recordings(sp["test_eval"], work, a.test_seed)
    models = [Path(m) for m in a.model]
    db = None
    for lead in a.train_leads:
        out = work / f"lead{lead}_s{a.steps}_n{a.nets}x{a.limb_nets}.npz"
        models.append(out)
        if out.exists():
            continue
        if db is None:
            db = training_database(sp["train"], FULL, cache=a.cache or str(work / "clips"),
                                   jobs=os.cpu_count() or 1,
                                   progress=progress_printer("database"))
        t = time.monotonic()
        m = train_recipe(db, FULL, progress=progress_printer(f"train lead {lead}"),
                         steps=a.steps, n_nets=a.nets, limb_nets=a.limb_nets, lead_frames=lead)
        m.save(out)
        print(f"{out.name}: {time.monotonic() - t:.0f} s", file=sys.stderr)
    print(f"Live stream (causal Butterworth order 2, the daemon's filter) on "
          f"{len(sp['test_eval'])} held-out recordings (seed {a.test_seed}); lead: frames past "
          "its window's newest frame each model predicts; cutoff 0 = unfiltered.\n")
    print("| model | lead | cutoff Hz | angle_err_deg | jitter_ratio | lag_ms |")
    print("|---|---|---|---|---|---|")
    prepared: dict[str, list[ScoredPair]] = {}  # the recordings' inputs, per layout and body
    for path in models:
        model = load_pose_model(path)
        key = json.dumps([model.layout.to_json(), model.joint_names])
        if key not in prepared:
            prepared[key] = [prepare_pair(model, str(test / f"{p.stem}.gt.bvh"),
                                          str(test / f"{p.stem}.hid")) for p in sp["test_eval"]]
        pairs = prepared[key]
        for fc in a.cutoffs:
            model.causal_cutoff_hz = fc
            o = summarise([pr.score(model.predict(pr.X, pr.available, smooth="causal"))
                           for pr in pairs])
            print(f"| {path.name} | {model.lead_frames} | {fc:g} | {o['angle_err_deg']:.2f} | "
                  f"{o['jitter_ratio']:.2f} | {o['lag_ms']:.1f} |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
