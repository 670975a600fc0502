"""Pose-model benchmark (driven by tools/bench-model): step latency, throughput, training time,
per-frame cost vs database size. Not a test: numbers depend on the machine and its load."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from wiimocapd.training.dataset import Database, build_from_bvh  # noqa: E402
from wiimocapd.model.runtime import PoseModel  # noqa: E402
from wiimocapd.training.fit import train_model  # noqa: E402


def step_times(model, X: np.ndarray, repeat: int = 1,
               clock=time.perf_counter) -> np.ndarray:
    """Live step durations (ms) by ``clock``: wall time, or ``time.thread_time`` for the CPU
    time of this thread alone (what other processes on a shared host do not inflate)."""
    st = model.stream()
    av = np.ones(model.n_sensors, bool)
    out = []
    for _ in range(repeat):
        st.reset()
        for x in X:
            a = x.reshape(-1, 3)
            t0 = clock()
            st.step(a, av)
            out.append(clock() - t0)
    return 1000.0 * np.asarray(out[50:])  # ms, without the first warm-up frames


def predict_times(model, X: np.ndarray) -> np.ndarray:
    """The method's forward pass alone on one precomputed window per frame (no windowing,
    low-pass or quaternion decode: `step_times` has those)."""
    W = model.windows(X)
    out = []
    for w in W:
        t0 = time.perf_counter()
        model.predict_window(w)
        out.append(time.perf_counter() - t0)
    return 1000.0 * np.asarray(out[50:])


def host_speed_s() -> float:
    """Seconds for a fixed pure-Python loop (10 M additions), best of 3: the yardstick printed
    beside the figures, since this host's cores are a VM's and their speed varies by day."""
    best = float("inf")
    for _ in range(3):
        t = time.perf_counter()
        s = 0
        for i in range(10_000_000):
            s += i
        best = min(best, time.perf_counter() - t)
    return best


def replicate(db: Database, factor: int, rng: np.random.Generator) -> Database:
    """The database repeated ``factor`` times, sensors perturbed by 0.02 g white noise."""
    if factor == 1:
        return db
    reps = [db.sensors_g] + [db.sensors_g + rng.normal(0, 0.02, db.sensors_g.shape)
                             .astype(np.float32) for _ in range(factor - 1)]
    n_clips = len(db.clips)
    clip = np.concatenate([db.clip + k * n_clips for k in range(factor)]).astype(np.int32)
    return Database(np.concatenate(reps), np.tile(db.fresh, (factor, 1)),
                    np.tile(db.quats, (factor, 1, 1)), np.tile(db.root_position, (factor, 1)),
                    clip, db.skeleton, db.layout, db.clips * factor, db.profile, db.seed)


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--database", help="prebuilt database of all 60 clips (skips synthesis)")
    ap.add_argument("--mocap", default=str(ROOT.parent / "shared" / "mocap"))
    ap.add_argument("--methods", default="limbheads,limbnet,xie2008,knn,ridge,mean")
    ap.add_argument("--scale-methods", default="limbheads,xie2008")
    ap.add_argument("--factors", default="1,4,16")
    ap.add_argument("--rounds", type=int, default=5,
                    help="scaling table: times each model's steps this many times, in turns")
    ap.add_argument("--no-augmented", action="store_true",
                    help="skip training the default configuration (mirror + tempo clips)")
    ap.add_argument("--model", metavar="MODEL.npz",
                    help="only time this trained model's live step on --recording (no "
                         "training, no ../shared), e.g. wiimocapd/data/default-model.npz")
    ap.add_argument("--recording", metavar="REC.hid", default=str(ROOT / "fixtures" / "demo.hid"),
                    help="with --model: the frames to step through (default fixtures/demo.hid)")
    ap.add_argument("--passes", type=int, default=20,
                    help="with --model: times over the recording (default 20)")
    a = ap.parse_args()
    rng = np.random.default_rng(0)
    print(f"host speed: 10 M pure-Python additions in {host_speed_s():.2f} s (best of 3; "
          "compare runs by it)")
    if a.model:
        return time_trained(Path(a.model), Path(a.recording), a.passes)
    if a.database:
        db = Database.load(a.database)
        print(f"database: {a.database} (prebuilt, {db.n_frames} frames, {len(db.clips)} clips)")
    else:
        paths = sorted(Path(a.mocap).glob("*.bvh"))
        t = time.monotonic()
        db = build_from_bvh(paths, profile="realistic", seed=0)
        print(f"database: synthesised {len(paths)} clips, {db.n_frames} frames in "
              f"{time.monotonic() - t:.1f} s (simulated controllers + capture pipeline)")
    Xq = np.asarray(db.sensors_g[: min(3000, db.n_frames)], dtype=np.float64)
    print("\nstep = the live StreamingEstimator.step (window, predict, causal low-pass, decode to "
          "unit quaternions);\npredict = the method's forward pass alone on one window (numpy)\n")
    print("| method | train s (all clips) | predict p50 ms | predict p99 ms | step p50 ms "
          "| step p99 ms | batch frames/s |")
    print("|---|---|---|---|---|---|---|")
    models = {}
    for m in a.methods.split(","):
        t = time.monotonic()
        model = train_model(db, m, seed=0)
        tt = time.monotonic() - t
        models[m] = model
        st = step_times(model, Xq)
        pt = predict_times(model, Xq)
        t = time.perf_counter()
        model.predict(np.asarray(db.sensors_g, dtype=np.float64), smooth="offline")
        fps = db.n_frames / (time.perf_counter() - t)
        print(f"| {m} | {tt:.1f} | {np.percentile(pt, 50):.4f} | {np.percentile(pt, 99):.4f} "
              f"| {np.percentile(st, 50):.4f} | {np.percentile(st, 99):.4f} | {fps:,.0f} |",
              flush=True)
    for m, model in models.items():
        bank = getattr(model._method, "_bank", None)
        if bank is not None:
            f32 = sum(a.nbytes for st in bank.stacks for a in (st[2], st[3], *st[4], *st[5]))
            print(f"{m}: weights {(f32 + bank.Wo.nbytes) / 1e6:.2f} MB (float32), all read "
                  f"by every frame")
    if not a.no_augmented:
        # the default configuration: every clip, its mirror image and two tempo variants
        paths = sorted(Path(a.mocap).glob("*.bvh"))
        t = time.monotonic()
        aug = Database.concat([db] + [build_from_bvh(paths, profile="realistic", seed=0, **kw)
                                      for kw in ({"mirror": True}, {"speed": 0.8},
                                                 {"speed": 1.25})])
        ts = time.monotonic() - t
        t = time.monotonic()
        train_model(aug, "limbheads", seed=0)
        print(f"\ndefault configuration (limbheads on all {len(paths)} clips + mirror images + "
              f"tempo 0.8x/1.25x, {aug.n_frames} frames): synthesis of the augmented clips "
              f"{ts:.1f} s, training {time.monotonic() - t:.1f} s", flush=True)
    print("\nper-frame streaming step vs database size (training data replicated with 0.02 g "
          "noise;\nxie2008 clusters every 4*factor-th frame so gmcluster sees the same ~5.8k "
          "frames;\nlimbnet trains epochs/factor so the number of gradient steps is the same;\n"
          f"steps timed after all of a method's trainings, its models taking turns over "
          f"{a.rounds} rounds, so the host's drift falls on every factor alike)\n")
    print("| method | factor | frames | train s | step p50 ms | step p99 ms | size |")
    print("|---|---|---|---|---|---|---|")
    factors = [int(v) for v in a.factors.split(",")]
    for m in a.scale_methods.split(","):
        trained = []
        for f in factors:
            big = replicate(db, f, rng)
            kw = {}
            if m == "xie2008":
                kw = {"subsample": 4 * f}
            elif m in ("limbnet", "limbheads"):
                kw = {"epochs": max(2, 30 // f)}
            t = time.monotonic()
            model = models[m] if f == 1 and m in models else train_model(big, m, seed=0, **kw)
            trained.append((f, big.n_frames, time.monotonic() - t, model))
            del big
        times: list[list[np.ndarray]] = [[] for _ in trained]
        for _ in range(a.rounds):
            for i, (_f, _n, _t, model) in enumerate(trained):
                times[i].append(step_times(model, Xq))
        for (f, n, tt, model), ts in zip(trained, times):
            st = np.concatenate(ts)
            print(f"| {m} | {f}x | {n} | {tt:.1f}{' (above)' if f == 1 and m in models else ''} | "
                  f"{np.percentile(st, 50):.4f} | {np.percentile(st, 99):.4f} | "
                  f"{model_size(model)} |", flush=True)
    return 0


def time_trained(path: Path, recording: Path, passes: int) -> int:
    """The live step and the forward pass of a trained model, frame by frame over the
    recording's frames (replayed through the capture pipeline), ``passes`` times."""
    from wiimocapd.model.runtime import load_pose_model
    from wiimocapd.synthesis.sync_take import replay_frames
    from wiimocapd.transports.recording import read_recording

    model = load_pose_model(path)
    frames = replay_frames(read_recording(recording), model.layout)
    X = np.stack([f.accel_g for f in frames]).reshape(len(frames), -1)
    st = step_times(model, X, repeat=passes)
    cpu = step_times(model, X, repeat=passes, clock=time.thread_time)
    pt = np.concatenate([predict_times(model, X) for _ in range(passes)])
    print(f"\n{model.method} ({path.name}) on {recording.name}: {len(frames)} frames x {passes} "
          f"passes, one thread, numpy")
    print("| what | p50 ms | p99 ms | max ms |\n|---|---|---|---|")
    for name, t in (("live step (window, predict, causal filter, decode), wall", st),
                    ("the same, CPU time of the thread", cpu),
                    ("forward pass alone, wall", pt)):
        print(f"| {name} | {np.percentile(t, 50):.4f} | {np.percentile(t, 99):.4f} "
              f"| {t.max():.3f} |")
    return 0


def model_size(model: PoseModel) -> str:
    """What a frame's cost depends on: xie2008's clusters and RBF centres (capped at
    ``max_centres`` per cluster), the networks' weights."""
    est = model._method
    if hasattr(est, "rbfs_"):
        n = np.array([len(r.centres_) for r in est.rbfs_ if r is not None])
        return (f"{est.n_clusters} clusters, RBF centres mean {n.mean():.0f} / max {n.max()} "
                f"(cap {est.get_params()['max_centres']})")
    if hasattr(est, "nets_"):
        nets = [*est.nets_, *getattr(est, "limb_nets_", [])]
        return f"{len(nets)} networks, {sum(w.size for n in nets for w in n.Ws):,} weights"
    return "-"


if __name__ == "__main__":
    sys.exit(main())
