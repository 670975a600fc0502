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
from collections.abc import Callable
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from wiimocapd.training.dataset import Database, build_from_bvh  # noqa: E402
from wiimocapd.model import features as F  # noqa: E402
from wiimocapd.model.metrics import angle_errors_deg, jitter_ratio, lag_ms  # noqa: E402
from wiimocapd.model.methods.limbs import LimbHeads  # noqa: E402
from wiimocapd.model.runtime import PoseModel, load_pose_model  # noqa: E402
from wiimocapd.training.fit import train_model  # noqa: E402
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
    ap.add_argument("--sessions", type=int, default=1, metavar="N",
                    help="synthesise N sensor sessions of each plain clip (database seeds 0..N-1)")
    ap.add_argument("--mocap", default=str(ROOT.parent / "shared" / "mocap"))
    ap.add_argument("--work", default="/tmp/wiimocapd-cv", help="database cache")
    ap.add_argument("--seed", default="0", metavar="N[,N...]",
                    help="training seed, or several (scores and curves are then averaged over "
                         "them: the spread over seeds is the noise floor of a comparison)")
    ap.add_argument("--save", metavar="DIR", help="also write each fold's model to DIR/foldK.npz "
                    "(DIR/foldK_seedN.npz with several seeds)")
    ap.add_argument("--load", metavar="DIR",
                    help="score the fold models saved by an earlier --save instead of training")
    ap.add_argument("--tune-alpha", action="store_true",
                    help="limbheads: also choose each limb joint's blend weight (alpha_per_joint, "
                         "left and right tied) on the folds, and print it with its CV score")
    ap.add_argument("--tune-prior", action="store_true",
                    help="limbheads: also choose each joint's pull towards the training mean "
                         "pose (prior_per_joint, left and right tied; with the model's own "
                         "alpha), and print it with its CV score")
    ap.add_argument("--folds", default="1,2,3", metavar="K[,K...]",
                    help="score these folds only (1-3; a quick first look at a change)")
    ap.add_argument("--live", action="store_true",
                    help="also score the causal (live) filter at several cutoffs: angle error, "
                         "jitter and lag (choosing causal_cutoff_hz)")
    a = ap.parse_args()
    seeds = [int(v) for v in str(a.seed).split(",")]
    try:
        only = sorted({int(v) - 1 for v in str(a.folds).split(",")})
    except ValueError:
        only = []
    if not only or only[0] < 0 or only[-1] > 2:
        ap.error(f"--folds: expected fold numbers 1-3, got {a.folds!r}")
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
            build_from_bvh(train, profile="realistic", **{"seed": 0, **kw}).save(path)  # type: ignore[arg-type]
        return Database.load(path)

    db = database("plain")
    extra = [database(f"plain_seed{k}", seed=k) for k in range(1, a.sessions)]
    extra += ([database("mirror", mirror=True)] if a.mirror else [])
    extra += [database(f"speed{v}", speed=float(v)) for v in a.speeds.split(",") if v]
    order = np.random.default_rng(0).permutation(len(db.clips))
    folds = [sorted(order[i::3].tolist()) for i in range(3)]
    errs = np.full((len(seeds), 3), np.nan)
    grids: list[np.ndarray] = []
    prior_grids: list[np.ndarray] = []
    lives: list[np.ndarray] = []
    live_own: list[float] = []
    for si, seed in enumerate(seeds):
        for k, held in enumerate(folds):
            if k not in only:
                continue
            t = time.monotonic()
            rest = [i for i in range(len(db.clips)) if i not in held]
            name = f"fold{k}.npz" if len(seeds) == 1 else f"fold{k}_seed{seed}.npz"
            if a.load:
                per_seed = Path(a.load) / f"fold{k}_seed{seed}.npz"  # saved with several seeds
                model = load_pose_model(per_seed if per_seed.exists() else Path(a.load) / name)
            else:
                model = train_model(Database.concat([d.subset(rest) for d in (db, *extra)]),
                                    a.method, seed=seed, **params)
            if a.save:
                Path(a.save).mkdir(parents=True, exist_ok=True)
                model.save(Path(a.save) / name)
            test = db.subset(held)
            e = [angle_errors_deg(model.predict(np.asarray(test.sensors_g[r], dtype=np.float64),
                                                smooth="offline"),
                                  F.tilt_only(test.quats[r])).reshape(-1)
                 for r in (test.clip_frames(c) for c in range(len(test.clips)))]
            errs[si, k] = float(np.concatenate(e).mean())
            print(f"seed {seed} fold {k + 1}/3: {errs[si, k]:.3f} deg "
                  f"({time.monotonic() - t:.0f} s)", flush=True)
            if a.tune_alpha:
                grids.append(alpha_grid(model, test))
            if a.tune_prior:
                prior_grids.append(prior_grid(model, test))
            if a.live:
                lives.append(live_grid(model, test))
                live_own.append(model.causal_cutoff_hz)
    print(f"{a.method} {params} mirror={a.mirror} speeds={a.speeds or '-'} "
          f"sessions={a.sessions} seed={a.seed}: "
          f"folds {' '.join(f'{e:.2f}' for e in errs.mean(axis=0)[only])}"
          f"{'' if len(only) == 3 else ' (' + a.folds + ' only)'}, "
          f"mean {np.nanmean(errs):.3f} deg"
          + (f" (per seed {' '.join(f'{e:.3f}' for e in np.nanmean(errs, axis=1))})"
             if len(seeds) > 1 else ""))
    if a.live:
        report_live(np.array(lives), live_own[0])
    if a.tune_alpha:
        report_grid(np.array(grids), list(db.skeleton.names),
                    {n for _own, joints in LimbHeads.LIMBS for n in joints}, "alpha_per_joint")
    if a.tune_prior:
        report_grid(np.array(prior_grids), list(db.skeleton.names), set(db.skeleton.names),
                    "prior_per_joint")
    return 0


ALPHAS = np.round(np.linspace(0.0, 1.0, 11), 2)
LIVE_CUTOFFS = (3.0, 4.0, 5.0, 6.0, 8.0)


def clip_raws(model: PoseModel, test: Database) -> list[np.ndarray]:
    """The unsmoothed pose vectors of each of the fold's clips (each its own sequence)."""
    return [model._raw(*model._check_inputs(
        np.asarray(test.sensors_g[test.clip_frames(c)], dtype=np.float64), None))[0]
        for c in range(len(test.clips))]


def clip_truths(test: Database) -> list[np.ndarray]:
    """The ground-truth poses of each of the fold's clips, root tilt only (as scored)."""
    return [F.tilt_only(test.quats[test.clip_frames(c)]) for c in range(len(test.clips))]


def live_grid(model: PoseModel, test: Database) -> np.ndarray:
    """(len(LIVE_CUTOFFS), 3): angle error, jitter ratio and lag (ms) of the causal filter at
    each cutoff, over the fold's clips (angle: all frames; jitter and lag: clip means)."""
    sk = model.source_skeleton  # the raw outputs and the database share its space
    raws, gts = clip_raws(model, test), clip_truths(test)
    own = model.causal_cutoff_hz
    out = []
    try:
        for hz in LIVE_CUTOFFS:
            model.causal_cutoff_hz = hz
            qs = [F.decode_poses(model._smooth(v, "causal"), model.reference) for v in raws]
            out.append([np.concatenate([angle_errors_deg(q, g).reshape(-1)
                                        for q, g in zip(qs, gts)]).mean(),
                        np.mean([jitter_ratio(sk, q, g) for q, g in zip(qs, gts)]),
                        np.nanmean([lag_ms(q, g) for q, g in zip(qs, gts)])])
    finally:
        model.causal_cutoff_hz = own
    return np.array(out)


def report_live(lives: np.ndarray, own: float) -> None:
    """The causal filter's cutoff grid, mean over folds (and seeds)."""
    m = lives.mean(axis=0)
    print("live (causal) filter, mean over folds:\n  cutoff Hz  angle_err_deg  jitter_ratio  "
          "lag_ms")
    for hz, (e, j, lag) in zip(LIVE_CUTOFFS, m):
        print(f"  {hz:9.1f}  {e:13.3f}  {j:12.2f}  {lag:6.0f}"
              + ("   <- the model's causal_cutoff_hz" if hz == own else ""))
    smooth = [hz for hz, row in zip(LIVE_CUTOFFS, m) if row[1] <= 1.0]
    if smooth:
        print(f"  highest cutoff as smooth as the mocap (jitter_ratio <= 1): {max(smooth):g} Hz")


def smoothed_clips(model: PoseModel, test: Database, **params: object) -> list[np.ndarray]:
    """The fold's clips through the model with ``params`` over its own for this call (the
    bank refolded, then restored): offline-smoothed pose vectors, one array per clip."""
    est = model._method
    saved = est.get_params()
    est.set_params(**params)
    est._fold()
    try:
        return [model._smooth(v, "offline") for v in clip_raws(model, test)]
    finally:
        est.set_params(**saved)
        est._fold()


def grid_errors(model: PoseModel, test: Database,
                blend: Callable[[float, int], np.ndarray]) -> np.ndarray:
    """Mean error per joint (len(ALPHAS), n_joints) on the fold's clips of ``blend(w, clip)``,
    a smoothed pose vector per clip, for each weight w of the grid."""
    gts = clip_truths(test)
    return np.array([np.concatenate([
        angle_errors_deg(F.decode_poses(blend(w, c), model.reference), gt)
        for c, gt in enumerate(gts)]).mean(axis=0) for w in ALPHAS])


def alpha_grid(model: PoseModel, test: Database) -> np.ndarray:
    """Error per joint for each limb blend weight. The offline low-pass is linear, so blending
    smoothed global-only and limb-only outputs equals smoothing the blend: two predictions per
    clip serve the whole grid."""
    glob, limb = (smoothed_clips(model, test, alpha=a, alpha_per_joint={}) for a in (0.0, 1.0))
    return grid_errors(model, test, lambda w, c: (1 - w) * glob[c] + w * limb[c])


def prior_grid(model: PoseModel, test: Database) -> np.ndarray:
    """Error per joint for each weight of the training mean pose (``(1 - w) * model + w *
    mean``, the model's other parameters as trained). Linear before the low-pass, whose output
    for a constant is that constant: one prediction per clip serves the whole grid."""
    outs = smoothed_clips(model, test, prior_per_joint={})
    mean = model._method.y_mean_
    return grid_errors(model, test, lambda w, c: (1 - w) * outs[c] + w * mean)


def report_grid(grids: np.ndarray, names: list[str], tuned: set[str], param: str) -> None:
    """The per-joint-type weight minimising the mean over the fold models (folds, or folds ×
    seeds), and the CV score it gives."""
    mean = grids.mean(axis=0)  # folds weighted equally, as the CV score
    curves: dict[str, np.ndarray] = {}  # joint -> error curve of its type (left and right tied)
    for j, n in enumerate(names):
        if n in tuned:  # the others do not depend on the weight
            pair = [names.index(m) for m in (n[:-2] + "_L", n[:-2] + "_R") if m in names] \
                if n.endswith(("_L", "_R")) else [j]
            curves[n] = mean[:, pair].mean(axis=1)
    chosen = {n: int(np.argmin(c)) for n, c in curves.items()}
    per_joint = {n: float(ALPHAS[c]) for n, c in chosen.items()}
    idx = [chosen.get(n, 0) for n in names]
    folds = [float(np.mean([g[i, j] for j, i in enumerate(idx)])) for g in grids]
    print("  joint       error at weight = " + " ".join(f"{v:5.2f}" for v in ALPHAS))
    for n, c in curves.items():
        if not n.endswith("_R"):
            print(f"  {n.removesuffix('_L'):10s}" + " " * 20 + " ".join(f"{v:5.2f}" for v in c)
                  + f"  -> {ALPHAS[chosen[n]]}")
    print(f"{param}: folds {' '.join(f'{e:.2f}' for e in folds)}, mean "
          f"{np.mean(folds):.3f} deg\n  --param '{param}={json.dumps(per_joint)}'")


if __name__ == "__main__":
    sys.exit(main())
