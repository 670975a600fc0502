"""3-fold cross-validation of a pose model over the training clips (driven by tools/cv-model).

How the default's recipe was chosen (docs/model.md): whole training clips of
wiimocapd/model/splits.py in 3 folds (a fixed permutation), each fold's model trained on the
other two folds' clips (plus their mirror images and tempo variants when asked), scored by the
mean local angle error after the offline low-pass on the fold's clips (database sensors: the
realistic profile, seed 0). The 12 test clips are never read.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from wiimocapd.database import Database, build_from_bvh  # noqa: E402
from wiimocapd.model import features as F  # noqa: E402
from wiimocapd.model.metrics import angle_errors_deg  # noqa: E402
from wiimocapd.model.runtime import train_model  # noqa: E402
from wiimocapd.model.splits import split_paths  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--method", default="limbheads")
    ap.add_argument("--param", action="append", default=[], metavar="KEY=JSON",
                    help="method parameter override (JSON value or bare string), "
                         "e.g. --param loss=mse")
    ap.add_argument("--mirror", action="store_true", help="train on mirrored clips too")
    ap.add_argument("--speeds", default="", metavar="F,...", help="and tempo variants")
    ap.add_argument("--mocap", default=str(ROOT.parent / "shared" / "mocap"))
    ap.add_argument("--work", default="/tmp/wiimocapd-cv", help="database cache")
    a = ap.parse_args()
    params: dict[str, object] = {}
    for item in a.param:
        k, _, v = item.partition("=")
        try:
            params[k] = json.loads(v)
        except json.JSONDecodeError:  # a bare string, as `wiimocapd train --param` takes it
            params[k] = v
    work = Path(a.work)
    work.mkdir(parents=True, exist_ok=True)
    train = split_paths(a.mocap)["train"]

    def database(tag: str, **kw: object) -> Database:
        path = work / f"{tag}.npz"
        if not path.exists():
            build_from_bvh(train, profile="realistic", seed=0, **kw).save(path)  # type: ignore[arg-type]
        return Database.load(path)

    db = database("plain")
    extra = ([database("mirror", mirror=True)] if a.mirror else [])
    extra += [database(f"speed{v}", speed=float(v)) for v in a.speeds.split(",") if v]
    order = np.random.default_rng(0).permutation(len(db.clips))
    folds = [sorted(order[i::3].tolist()) for i in range(3)]
    errs = []
    for k, held in enumerate(folds):
        t = time.monotonic()
        rest = [i for i in range(len(db.clips)) if i not in held]
        model = train_model(Database.concat([d.subset(rest) for d in (db, *extra)]),
                            a.method, seed=0, **params)
        test = db.subset(held)
        e = [angle_errors_deg(model.predict(np.asarray(test.sensors_g[r], dtype=np.float64),
                                            smooth="offline"),
                              F.tilt_only(test.quats[r])).reshape(-1)
             for r in (test.clip_frames(c) for c in range(len(test.clips)))]
        errs.append(float(np.concatenate(e).mean()))
        print(f"fold {k + 1}/3: {errs[-1]:.3f} deg ({time.monotonic() - t:.0f} s)", flush=True)
    print(f"{a.method} {params} mirror={a.mirror} speeds={a.speeds or '-'}: "
          f"folds {' '.join(f'{e:.2f}' for e in errs)}, mean {np.mean(errs):.3f} deg")
    return 0


if __name__ == "__main__":
    sys.exit(main())
