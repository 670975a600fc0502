"""Any skeleton in, any skeleton out (issue 16): eval across skeletons, a model trained on a mix
of skeletons that loads, streams and evaluates, export onto another skeleton."""

from __future__ import annotations

import contextlib
import io
from pathlib import Path

import numpy as np
import pytest
import structlog
from daemon_support import replay_stream

from wiimocapd.cli import main
from wiimocapd.synthesis.takes import load_take
from wiimocapd.skeleton import quat
from wiimocapd.skeleton.bvh import read_bvh, write_bvh
from wiimocapd.skeleton.kinematics import motion_to_clip
from wiimocapd.skeleton.retarget import load_target, motion_on_target

ROOT = Path(__file__).resolve().parent.parent
FIX = ROOT / "fixtures"
DEMO_HID = FIX / "demo.hid"
DEMO_GT = FIX / "demo.gt.bvh"
BUNDLED = ROOT / "wiimocapd" / "data" / "default-model.npz"
CLIP = FIX / "mocap" / "dataset-1_bow_normal_001.bvh"


def on_cmu(src: Path, dst: Path, name: str = "cmu-daz", rate_hz: float = 60.0) -> Path:
    """A BVH clip retargeted onto a CMU-convention skeleton (fixtures/skeletons)."""
    take = load_take(src, rate_hz=rate_hz)
    motion = motion_on_target(take.pose, load_target(FIX / "skeletons" / f"{name}.bvh"))
    write_bvh(motion_to_clip(motion, channel_order="ZYX", with_positions="auto"), dst)
    return dst


def test_eval_scores_the_same_whatever_the_ground_truths_skeleton(tmp_path):
    from wiimocapd.commands.evaluate import evaluate_pair
    from wiimocapd.model.runtime import load_pose_model

    model = load_pose_model(BUNDLED)
    cmu_gt = on_cmu(DEMO_GT, tmp_path / "demo.cmu.gt.bvh")
    assert read_bvh(cmu_gt).joints[0].name == "hip"
    a, _, gt_a = evaluate_pair(model, str(DEMO_GT), str(DEMO_HID))
    b, _, gt_b = evaluate_pair(model, str(cmu_gt), str(DEMO_HID))
    assert np.degrees(quat.geodesic_angle(gt_a, gt_b)).max() < 0.01  # BVH text rounding only
    assert abs(a["angle_err_deg"] - b["angle_err_deg"]) < 0.5
    # positions are on the canonical body with the ground truth's bone lengths: the CMU test
    # skeleton's proportions differ (longer arms), so its centimetres do too
    assert a["pos_err_cm"] > 0 and b["pos_err_cm"] > 0
    assert a["angle_err_deg"] < 15  # and the bundled model is right on the demo, not only equal


def test_model_trained_on_a_mix_of_skeletons_loads_streams_and_evaluates(tmp_path):
    from wiimocapd.training.dataset import build_from_bvh
    from wiimocapd.model.runtime import load_pose_model
    from wiimocapd.training.fit import train_model

    cmu = on_cmu(FIX / "mocap" / "dataset-1_walk_normal_001.bvh", tmp_path / "walk_cmu.bvh",
                 "cmu-motionbuilder", rate_hz=120.0)
    with structlog.testing.capture_logs():
        db = build_from_bvh([CLIP, cmu])
    assert db.skeleton.is_canonical and len(db.clips) == 2
    path = tmp_path / "mixed.npz"
    train_model(db, method="ridge").save(path)
    model = load_pose_model(path)
    assert model.source_skeleton.is_canonical and model.skeleton.is_canonical
    # evaluates, against ground truth of either skeleton
    syn = tmp_path / "syn"
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        assert main(["synth", str(cmu), "--out", str(syn), "--seed", "3"]) == 0
        assert main(["eval", "--model", str(path), "--bvh", str(syn / "walk_cmu.gt.bvh"),
                     "--hid", str(syn / "walk_cmu.hid"), "--json", str(tmp_path / "e.json")]) == 0
    import json

    overall = json.loads((tmp_path / "e.json").read_text())["overall"]
    assert 0 < overall["angle_err_deg"] < 40
    # streams: the daemon serves it, and its skeleton message is the T-pose body
    got = replay_stream(syn / "walk_cmu.hid", path, tmp_path / "daemon.log")
    skel = next(b for t, b in got if t == "skeleton")
    poses = [b for t, b in got if t == "pose"]
    assert skel["rest"] == "tpose" and len(skel["rest_rotations"]) == 18
    assert len(poses) > 100 and all(p["joints_version"] == skel["joints_version"] for p in poses)


def test_a_model_file_of_the_bandai_bind_pose_serves_canonical_poses(tmp_path):
    """Files trained before the canonical space (the bundled model until issue 21) hold
    rotations and strap faces relative to the Bandai bind pose; what they return is canonical."""
    import json

    from synthetic_db import synthetic_db

    from wiimocapd.model.runtime import load_pose_model
    from wiimocapd.skeleton.canonical import to_canonical
    from wiimocapd.training.fit import train_model

    old = train_model(synthetic_db(n_clips=2, frames=120), "ridge")
    header = json.loads((FIX / "models" / "bandai-bind-pose-header.json").read_text())
    old.header.update(jointset=header["jointset"], layout=header["layout"])
    old.save(tmp_path / "bandai.npz")
    model = load_pose_model(tmp_path / "bandai.npz")
    assert not model.source_skeleton.is_canonical and model.skeleton.is_canonical
    assert model.source_skeleton.name == "bandai"
    from wiimocapd.layout import DEFAULT_LAYOUT

    assert model.layout == DEFAULT_LAYOUT  # its file's bone-frame faces, in canonical frames
    X = np.tile(model.x_mean.mean(), (5, 24))
    raw = model.predict(X, smooth="none", canonical=False)
    can = model.predict(X, smooth="none")
    conv = to_canonical(raw, model.source_skeleton)
    np.testing.assert_allclose(can[:, 1:], conv[:, 1:], atol=1e-12)
    # the root: the same tilt, heading removed in the canonical frame
    np.testing.assert_allclose(can[:, 0], quat.remove_heading(conv[:, 0]), atol=1e-12)
    st = model.stream()
    for x in X:
        step = st.step(x.reshape(8, 3), np.ones(8, bool))
    np.testing.assert_allclose(np.abs(np.sum(step.quat * model.predict(X, smooth="causal")[-1],
                                             axis=-1)), 1.0, atol=1e-9)


@pytest.mark.parametrize("skeleton", ["canonical", "cmu-daz", "model"])
def test_export_onto_a_skeleton(tmp_path, skeleton, capsys):
    target = skeleton if skeleton in ("canonical", "model") else str(
        FIX / "skeletons" / f"{skeleton}.bvh")
    out = tmp_path / "x.bvh"
    assert main(["export", "--hid", str(DEMO_HID), "--out", str(out), "--skeleton", target]) == 0
    clip = read_bvh(out)
    if skeleton == "cmu-daz":
        src = read_bvh(FIX / "skeletons" / "cmu-daz.bvh")
        assert clip.joint_names == src.joint_names
        np.testing.assert_allclose([j.offset for j in clip.joints], [j.offset for j in src.joints])
    else:
        assert clip.joints[0].name == "Hips" and len(clip.joints) == 18
    if skeleton == "model":  # the bundled model learnt canonical rotations: its own rest is
        np.testing.assert_allclose(clip.joints[1].offset, [0.0, 0.157, 0.0], atol=1e-3)  # that
    if skeleton == "canonical":
        np.testing.assert_allclose(clip.joints[1].offset, [0.0, 0.157, 0.0])
    # every skeleton gives the same canonical poses back
    back = load_take(out).pose.local_rotations
    ref = tmp_path / "ref.bvh"
    if skeleton != "canonical":
        assert main(["export", "--hid", str(DEMO_HID), "--out", str(ref)]) == 0
        want = load_take(ref).pose.local_rotations
        d = np.degrees(quat.geodesic_angle(back[:, 1:], want[:, 1:]))
        assert d.max() < 0.01
