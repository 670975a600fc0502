"""Synthesis end to end: simulated controllers + real capture reproduce the specific force."""

import io

import numpy as np
import pytest

from wiimocapd.synthesis.profiles import get_profile
from wiimocapd.synthesis.strike import add_strikes
from wiimocapd.synthesis.sync_take import replay_frames
from wiimocapd.synthesis.synth import frames_for_take, synthesize_session
from wiimocapd.synthesis.takes import load_take
from wiimocapd.skeleton.jointset import Pose
from wiimocapd.transports.recording import parse_recording

LATENCY_S = 0.004  # the simulated Wii Remote's report latency
# y and z lose their lowest bit (PROTOCOL 1.5): one step is 2 counts of ~104/g, ~0.02 g
QUANT_G = 2 / 100


def _still(take, n=120):
    """The take's first pose held still for n frames."""
    q = np.repeat(take.pose.local_rotations[:1], n, axis=0)
    p = np.repeat(take.pose.root_position[:1], n, axis=0)
    return take.with_pose(Pose(take.pose.jointset, q, p, take.pose.frame_time_s))


@pytest.fixture(scope="module")
def walk(mocap_dir):
    return load_take(mocap_dir / "dataset-1_walk_normal_001.bvh")


def test_still_pose_reads_one_g_within_quantisation(walk):
    still = _still(walk)
    r = synthesize_session(still, profile=get_profile("clean"), seed=1)
    _, a, fresh = r.arrays()
    late = a[30:]
    np.testing.assert_allclose(np.linalg.norm(late, axis=-1), 1.0, atol=2 * QUANT_G)
    np.testing.assert_allclose(late, np.broadcast_to(r.f_true_g[0], late.shape), atol=QUANT_G)


def test_replayed_recording_matches_specific_force(walk):
    """capture of the written .hid = synthesised specific force, within quantisation."""
    take, _ = add_strikes(walk)
    buf = io.StringIO()
    r = synthesize_session(take, profile=get_profile("clean"), seed=2, out=buf)
    frames = replay_frames(parse_recording(buf.getvalue().splitlines(), "mem.hid"))
    t = np.array([f.t for f in frames])
    a = np.stack([f.accel_g for f in frames])
    assert len(frames) == len(r.frames)
    np.testing.assert_allclose(t, np.arange(1, len(t) + 1) / 60, atol=1e-9)
    # a frame is the mean of the reports of its period, sampled LATENCY_S before arrival
    ref = np.stack([r.track.specific_force_g(t - LATENCY_S - s) for s in np.linspace(0, 1 / 60, 9)]
                   ).mean(axis=0)
    change = np.abs(r.track.specific_force_g(t) - r.track.specific_force_g(t - 1 / 60)).max(-1)
    smooth = np.repeat((change < 0.05)[:, :, None], 3, axis=2)
    smooth[:10] = False  # bring-up
    assert smooth.mean() > 0.2
    err = np.abs(a - ref)[smooth]
    assert np.percentile(err, 99) < QUANT_G + 0.01
    assert np.median(err) < QUANT_G / 2 + 0.005


def test_realistic_profile_loses_reports_but_no_frames(walk):
    take = walk
    r = synthesize_session(take, profile=get_profile("realistic"), seed=3)
    t, a, fresh = r.arrays()
    assert len(t) == int(np.floor((take.times[-1] + 0.2) * 60 + 1e-9))
    np.testing.assert_allclose(np.diff(t), 1 / 60)
    # 100 Hz into 60 Hz: almost every frame has a fresh sample; loss (2 %) and stalls leave holes
    assert 0.9 < fresh[20:].mean() < 1.0
    assert np.all(np.abs(a[:, 0::2]) <= 3.8) and np.all(np.abs(a[:, 1::2]) <= 2.6)
    ti, ri = frames_for_take(r, take.n_frames)
    assert len(ti) == take.n_frames - 1  # mocap frame 0 is at recording time 0: no tick yet


def test_seeded_synthesis_is_deterministic(walk):
    short = walk.with_pose(Pose(walk.pose.jointset, walk.pose.local_rotations[:90],
                                walk.pose.root_position[:90], walk.pose.frame_time_s))
    a1 = synthesize_session(short, profile=get_profile("realistic"), seed=5).arrays()[1]
    a2 = synthesize_session(short, profile=get_profile("realistic"), seed=5).arrays()[1]
    a3 = synthesize_session(short, profile=get_profile("realistic"), seed=6).arrays()[1]
    np.testing.assert_array_equal(a1, a2)
    assert not np.array_equal(a1, a3)
