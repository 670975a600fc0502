"""Evaluate a pose model (--model; without it the bundled default model) on recordings against
their ground-truth mocap.

Recordings (--hid) are paired with the ground-truth clips (--bvh, e.g. the CLIP.gt.bvh that
`wiimocapd synth` writes) in order. Recording frames come from the real capture pipeline
(`replay_frames`). Recording time = mocap time + offset, the offset read from the recording's
"offset_s:" comment (written by `wiimocapd synth`), else 0, or found from the fist strikes with
--offset auto, or given in seconds. The ground truth may be of any skeleton: estimate and
ground truth are compared in the canonical T-pose space (wiimocapd.skeleton.canonical).
Metrics per clip and overall (see wiimocapd.model.metrics):
frames, angle_err_deg (mean local geodesic joint angle error, root without heading),
rms_eq4_rad (the paper's Eq. 4 over ZXY Euler angles, wrapped), pos_err_cm (root-aligned, heading
from ground truth, on the canonical body with the ground truth's bone lengths), jitter_ratio,
lag_ms (how far the poses trail the motion, docs/model.md),
predict_ms_p50/p99 (streaming step time). ``--smooth causal`` evaluates the live path itself:
the streaming estimator's output frame by frame, what the daemon publishes with the model's
own filter.

A recording that holds a mounting calibration (A+B held, the still poses: `synth
--calibration-poses`, or a real session) is calibrated on replay exactly as the live daemon did;
``--score after-calibration`` (the default) scores the frames from the moment the first
calibration took effect (what a user who calibrates gets), ``all`` every frame.
"""

from __future__ import annotations

import argparse
import json
import math
import re
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--model", metavar="MODEL.npz",
                   help="the model to score (default: the bundled default model)")
    p.add_argument("--bvh", nargs="+", required=True, metavar="GT.bvh", help="ground truth")
    p.add_argument("--hid", nargs="+", required=True, metavar="REC.hid", help="recordings")
    p.add_argument("--json", metavar="OUT.json", help="write the metrics as JSON")
    p.add_argument("--plot", metavar="OUT.png", help="plot ground truth vs estimate (matplotlib)")
    p.add_argument("--offset", default="comment", metavar="auto|SECONDS",
                   help="recording minus mocap time: from the recording's comment (default), "
                        "'auto' (fist strikes) or a number")
    p.add_argument("--smooth", default="offline", choices=["offline", "causal", "none"],
                   help="smoothing of the estimate (default offline = zero-phase; causal = "
                        "the live stream, frame by frame)")
    p.add_argument("--drop-sensors", metavar="NAME,...",
                   help="treat these sensors as unavailable throughout (missing-sensor test)")
    p.add_argument("--score", default="after-calibration",
                   choices=["after-calibration", "take", "all"],
                   help="frames scored: from when the recording's first mounting calibration "
                        "took effect (default; every frame if it holds none), 'take': from "
                        "where the mocap take starts after synthesised calibration poses (the "
                        "'take from X s' comment of `synth --calibration-poses`), or all")
    p.add_argument("--calibration", default="recording", choices=["recording", "none"],
                   help="run the mounting calibration the recording holds (default), or "
                        "none: the raw readings (what the straps give uncalibrated)")
    p.add_argument("--name", help="label for the table header")


def take_start_from_comments(comments: list[str]) -> float:
    """Mocap time where the take starts after ``synth --calibration-poses`` ("take from X s")."""
    for c in comments:
        m = re.search(r"take from ([0-9.]+) s", c)
        if m:
            return float(m.group(1))
    return 0.0


def offset_from_comments(comments: list[str]) -> float | None:
    """The ``offset_s: X`` written by ``wiimocapd synth`` into the recording's comments."""
    for c in comments:
        m = re.search(r"offset_s:\s*([-+0-9.eE]+)", c)
        if m:
            try:
                return float(m.group(1))
            except ValueError:
                return None
    return None


@dataclass
class ScoredPair:
    """One recording made ready to score: the model's input frames (after the recording's own
    stages), which of them meet which ground-truth frames, and the body to score on."""

    clip: str
    X: Any  # (n, 3 * n_sensors) g, the model's input per capture frame
    available: Any  # (n, n_sensors) bool
    take_frames: Any  # indices of the scored ground-truth frames
    record_frames: Any  # the capture frame each of them meets
    gt: Any  # (len(take_frames), J, 4) canonical ground truth
    body: Any  # the canonical body with the ground truth's bone lengths

    def score(self, est_all: Any, step_times_s: Any = None) -> dict[str, Any]:
        """Metrics of an estimate of every capture frame (n, J, 4) on the scored frames."""
        from ..model.metrics import clip_metrics

        return {"clip": self.clip, **clip_metrics(self.body, est_all[self.record_frames],
                                                  self.gt, 60.0, step_times_s)}


def prepare_pair(model: Any, bvh: str, hid: str, offset: str = "comment",
                 drop: tuple[str, ...] = (), score: str = "after-calibration",
                 calibration: str = "recording") -> ScoredPair:
    """A recording through the capture pipeline and its stages, paired with its ground truth
    (see :func:`evaluate_pair`)."""
    import numpy as np

    from ..config import parse_config
    from ..errors import ConfigError
    from ..stages import model_inputs, offline_stages
    from ..synthesis.sync_take import replay_frames, sync_recording
    from ..synthesis.takes import load_take
    from ..skeleton.canonical import canonical_body
    from ..transports.recording import read_recording

    take = load_take(bvh)
    if take.skeleton.names != model.joint_names:
        raise ConfigError(f"{bvh}: joint set {take.skeleton.names} differs from the model's")
    rec = read_recording(hid)
    if offset == "auto":
        sync, frames = sync_recording(take, Path(hid), layout=model.layout)
        off = float(sync.offset_s)
    else:
        frames = replay_frames(rec, model.layout)
        if offset == "comment":
            off = offset_from_comments(rec.comments) or 0.0
        else:
            try:
                off = float(offset)
            except ValueError as err:
                raise ConfigError(f"--offset: expected auto or seconds, got {offset!r}") from err
    if not frames:
        raise ConfigError(f"{hid}: the recording holds no frames")
    config = parse_config({"mounting": {"enabled": calibration == "recording"}})
    chain = offline_stages(model.layout, rec, config)
    X, av = model_inputs(frames, chain)
    cal = next((st for kind, st in zip(chain.kinds, chain.stages, strict=True)
                if kind == "calibration"), None)
    done = getattr(getattr(cal, "stage", None), "calibrated_at", [])
    calibrated_at = done[0] if done else None
    for name in drop:
        av[:, model.sensor_names.index(name)] = False
    rate = 60.0
    ticks = np.rint((np.arange(take.n_frames) / rate + off) * rate).astype(int) - 1
    ok = (ticks >= 0) & (ticks < len(frames))
    if score == "after-calibration" and calibrated_at is not None:
        t_frames = np.array([f.t for f in frames])
        ok &= t_frames[np.clip(ticks, 0, len(frames) - 1)] >= calibrated_at
    elif score == "take":
        ok &= np.arange(take.n_frames) / rate >= take_start_from_comments(rec.comments) - 1e-9
    ti, ri = np.nonzero(ok)[0], ticks[ok]
    if len(ti) < 4:
        raise ConfigError(f"{hid}: fewer than 4 frames overlap the ground truth {bvh}")
    body = canonical_body(take.skeleton.names, take.skeleton.parents,
                          take.skeleton.bone_lengths())
    return ScoredPair(take.name.removesuffix(".gt"), X, av, ti, ri,
                      take.pose.local_rotations[ti], body)


def evaluate_pair(model: Any, bvh: str, hid: str, offset: str = "comment",
                  smooth: str = "offline", drop: tuple[str, ...] = (),
                  score: str = "after-calibration", calibration: str = "recording"
                  ) -> tuple[dict[str, Any], Any, Any]:
    """Metrics of one recording against its ground truth; also (estimate, ground truth)."""
    import numpy as np

    pair = prepare_pair(model, bvh, hid, offset, drop, score, calibration)
    X, av = pair.X, pair.available
    # the live path frame by frame (timed); with --smooth causal its output is the estimate
    st = model.stream()
    times = np.empty(len(X))
    live = np.empty((len(X), len(model.joint_names), 4))
    for i in range(len(X)):
        a = X[i].reshape(-1, 3)
        t0 = time.perf_counter()
        live[i] = st.step(a, av[i]).quat
        times[i] = time.perf_counter() - t0
    est_all = live if smooth == "causal" else model.predict(X, av, smooth=smooth)
    return pair.score(est_all, times), est_all[pair.record_frames], pair.gt


def format_table(rows: list[dict[str, Any]], overall: dict[str, Any], title: str = "") -> str:
    cols = [("frames", "frames", "{:d}"), ("angle_err_deg", "angle °", "{:.2f}"),
            ("rms_eq4_rad", "RMS eq4", "{:.3f}"), ("pos_err_cm", "pos cm", "{:.2f}"),
            ("jitter_ratio", "jitter", "{:.2f}"), ("lag_ms", "lag ms", "{:.0f}"),
            ("predict_ms_p50", "p50 ms", "{:.3f}"), ("predict_ms_p99", "p99 ms", "{:.3f}")]
    width = max([len(r["clip"]) for r in rows] + [7])
    lines = []
    if title:
        lines.append(title)
    lines.append(f"{'action':<{width}} " + " ".join(f"{h:>8}" for _, h, _ in cols))
    for r in [*rows, {"clip": "overall", **overall}]:
        cells = []
        for key, _, fmt in cols:
            v = r[key]
            cells.append(f"{'nan':>8}" if isinstance(v, float) and math.isnan(v)
                         else f"{fmt.format(v):>8}")
        lines.append(f"{r['clip']:<{width}} " + " ".join(cells))
    return "\n".join(lines)


def angle_curves(est: Any, gt: Any, joints: list[int]) -> tuple[Any, Any]:
    """ZXY Euler angles (degrees) of ``joints`` over time, ground truth and estimate, without
    the ±180° wrap: each curve is unwrapped, and the estimate put on the ground truth's branch
    (a joint near 180° would otherwise jump a full turn between two frames)."""
    import numpy as np

    from ..skeleton import quat

    g = np.degrees(np.unwrap(np.radians(quat.to_euler(gt[:, joints], "ZXY", degrees=True)),
                             axis=0))
    e = np.degrees(np.unwrap(np.radians(quat.to_euler(est[:, joints], "ZXY", degrees=True)),
                             axis=0))
    e -= 360.0 * np.round((e - g).mean(axis=0) / 360.0)
    return g, e


def plot(path: str, model: Any, pairs: list[tuple[str, Any, Any]]) -> None:
    """Figure 5-style: per clip, ground truth and estimate of a few joint angles over time;
    plus the mean error per joint over all clips."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ModuleNotFoundError:
        from ..errors import ConfigError

        raise ConfigError("--plot needs matplotlib: .venv/bin/pip install matplotlib "
                          "(or pip install 'wiimocapd[plot]')") from None
    import numpy as np

    from ..model.metrics import angle_errors_deg

    joints = ["UpperArm_L", "LowerArm_L", "UpperLeg_R", "LowerLeg_R"]
    ji = [model.joint_names.index(j) for j in joints]
    n = len(pairs)
    fig, axes = plt.subplots(n + 1, 1, figsize=(11, 2.4 * (n + 1)), squeeze=False)
    errs = []
    for ax, (name, est, gt) in zip(axes[:, 0], pairs):
        t = np.arange(len(gt)) / 60.0
        g, e = angle_curves(est, gt, ji)
        for k, j in enumerate(joints):
            line, = ax.plot(t, g[:, k, 0], lw=1.2, label=f"{j} Z (mocap)")
            ax.plot(t, e[:, k, 0], lw=1.0, ls="--", color=line.get_color(), label=f"{j} Z (est.)")
        ax.set_title(name, fontsize=9)
        ax.set_ylabel("deg")
        errs.append(angle_errors_deg(est, gt))
    axes[0, 0].legend(fontsize=6, ncol=4, loc="upper right")
    axes[-2, 0].set_xlabel("time (s)")
    allerr = np.concatenate(errs).mean(axis=0)
    ax = axes[-1, 0]
    ax.bar(range(len(allerr)), allerr)
    ax.set_xticks(range(len(allerr)), model.joint_names, rotation=60, fontsize=7)
    ax.set_ylabel("mean error (deg)")
    ax.set_title(f"{model.method}: local angle error per joint (root without heading)",
                 fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def run(args: argparse.Namespace) -> int:
    from ..bundled import model_or_bundled
    from ..errors import ConfigError
    from ..model.metrics import summarise
    from ..model.runtime import load_pose_model

    if len(args.bvh) != len(args.hid):
        raise ConfigError(f"expected as many --bvh as --hid files, got {len(args.bvh)} and "
                          f"{len(args.hid)}")
    model_path = model_or_bundled(args.model)
    if args.model is None:
        print(f"eval: the bundled default model {model_path}", file=sys.stderr, flush=True)
    model = load_pose_model(model_path)
    drop = tuple(s.strip() for s in (args.drop_sensors or "").split(",") if s.strip())
    for s in drop:
        if s not in model.sensor_names:
            raise ConfigError(f"--drop-sensors: unknown sensor {s!r}; known: "
                              f"{', '.join(model.sensor_names)}")
    rows, pairs = [], []
    for i, (bvh, hid) in enumerate(zip(args.bvh, args.hid)):
        print(f"eval: {i + 1}/{len(args.bvh)} {hid}", file=sys.stderr, flush=True)
        row, est, gt = evaluate_pair(model, bvh, hid, args.offset, args.smooth, drop,
                                     args.score, args.calibration)
        rows.append(row)
        pairs.append((row["clip"], est, gt))
    overall = summarise(rows)
    title = args.name or (f"{model.method} ({','.join(model.used_sensors)}"
                          + (f"; dropped {','.join(drop)}" if drop else "") + f"; {args.smooth})")
    print(format_table(rows, overall, title))
    if args.json:
        out = {"model": str(model_path), "method": model.method, "smooth": args.smooth,
               "used_sensors": list(model.used_sensors), "dropped_sensors": list(drop),
               "overall": overall, "clips": rows}
        Path(args.json).write_text(json.dumps(out, indent=2) + "\n")
    if args.plot:
        plot(args.plot, model, pairs)
    return 0
