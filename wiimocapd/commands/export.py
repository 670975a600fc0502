"""Run a pose model over a recording and write the poses as BVH (Blender, MotionBuilder ...).

The model is --model, else the bundled default model. The root has no heading (accelerometers
cannot see it) and no translation: it stays at its rest height. Smoothing as in `eval` (default
zero-phase offline; --smooth causal is what the live stream gives).

--skeleton says what the poses are written on: `canonical` (default) the canonical T-pose body;
a BVH file, the rest pose, hierarchy and bone lengths of that file (your character, a CMU
skeleton ...; the joint names must fit a known convention); `model` the model's own joint set and
rest, i.e. its raw outputs (what export wrote before the canonical space, byte for byte).
"""

from __future__ import annotations

import argparse
import sys


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--model", metavar="MODEL.npz",
                   help="the pose model (default: the bundled default model)")
    p.add_argument("--hid", required=True, metavar="REC.hid", help="recording")
    p.add_argument("--out", required=True, metavar="POSES.bvh")
    p.add_argument("--smooth", default="offline", choices=["offline", "causal", "none"])
    p.add_argument("--skeleton", default="canonical", metavar="canonical|model|TARGET.bvh",
                   help="skeleton to write the poses on (default: the canonical T-pose body)")


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from ..bundled import model_or_bundled
    from ..errors import ConfigError
    from ..model.runtime import load_pose_model
    from ..synthesis.sync_take import replay_frames
    from ..skeleton.bvh import write_bvh
    from ..skeleton.canonical import canonical_body
    from ..skeleton.jointset import JOINTS_18, JOINTS_19, Pose, pose_to_motion
    from ..skeleton.kinematics import motion_to_clip
    from ..stages import model_inputs, offline_stages
    from ..skeleton.retarget import load_target, motion_on_target
    from ..transports.recording import read_recording

    model_path = model_or_bundled(args.model)
    if args.model is None:
        print(f"export: the bundled default model {model_path}", file=sys.stderr, flush=True)
    model = load_pose_model(model_path)
    recording = read_recording(args.hid)
    frames = replay_frames(recording, model.layout)
    if not frames:
        raise ConfigError(f"{args.hid}: the recording holds no frames")
    X, av = model_inputs(frames, offline_stages(model.layout, recording))
    js = next((j for j in (JOINTS_18, JOINTS_19) if j.joints == model.joint_names), None)
    if js is None:
        raise ConfigError(f"{model_path}: joint set {model.joint_names} is not a known set")
    if args.skeleton == "model":
        q = model.predict(X, av, smooth=args.smooth, canonical=False)
        sk = model.source_skeleton
        motion = pose_to_motion(Pose(js, q, np.tile(sk.offsets[0], (len(q), 1)), 1.0 / 60.0), sk)
    else:
        q = model.predict(X, av, smooth=args.smooth)
        if args.skeleton == "canonical":
            sk = canonical_body(js.joints, js.parents)
            motion = pose_to_motion(Pose(js, q, np.tile(sk.offsets[0], (len(q), 1)), 1.0 / 60.0),
                                    sk)
        else:
            target = load_target(args.skeleton, js)
            rest_height = target.jointset_skeleton.offsets[0]
            motion = motion_on_target(Pose(js, q, np.tile(rest_height, (len(q), 1)), 1.0 / 60.0),
                                      target)
    clip = motion_to_clip(motion, with_positions="auto")
    write_bvh(clip, args.out)
    print(f"{args.out}: {len(q)} frames, {motion.skeleton.n_joints} joints ({model.method}; "
          f"skeleton {args.skeleton})")
    return 0
