"""Synchronisation by the fist strikes recovers the offset that synth applied."""

import io

import numpy as np
import pytest

from wiimocapd.errors import SyncError
from wiimocapd.layout import DEFAULT_LAYOUT
from wiimocapd.synthesis.physics import sensor_track
from wiimocapd.synthesis.profiles import get_profile
from wiimocapd.synthesis.strike import add_strikes
from wiimocapd.synthesis.sync import estimate_sync
from wiimocapd.synthesis.sync_take import replay_frames
from wiimocapd.synthesis.synth import synthesize_session
from wiimocapd.synthesis.takes import load_take
from wiimocapd.transports.recording import parse_recording

CLIPS = [
    "dataset-1_walk_normal_001.bvh", "dataset-1_punch_normal_001.bvh",
    "dataset-1_bow_normal_001.bvh", "dataset-2_wave-both-hands_normal_001.bvh",
    "dataset-1_byebye_normal_001.bvh", "dataset-1_run_normal_001.bvh",
    "dataset-1_dash_normal_001.bvh", "dataset-2_raise-up-both-hands_normal_001.bvh",
    "dataset-1_guide_normal_001.bvh", "dataset-2_walk-turn-left_normal_001.bvh",
    "dataset-1_walk_happy_001.bvh",
]  # every real clip in fixtures/mocap


def _sync(take, frames):
    names = list(take.skeleton.names)
    gp, gr = take.global_pose()
    track = sensor_track(take.times, gp, gr, names, take.skeleton.offsets, DEFAULT_LAYOUT)
    virtual = track.specific_force_g(take.times)[:, [0, 2]]
    measured = np.stack([f.accel_g[[0, 2]] for f in frames])
    return estimate_sync(measured, virtual, gp[:, names.index("Hand_L")],
                         gp[:, names.index("Hand_R")], 60.0)


@pytest.mark.parametrize("i", range(len(CLIPS)))
def test_sync_recovers_random_offset_within_one_frame(mocap_dir, i):
    rng = np.random.default_rng(100 + i)
    offset = float(rng.uniform(-0.8, 0.8))
    take, _ = add_strikes(load_take(mocap_dir / CLIPS[i]))
    buf = io.StringIO()
    synthesize_session(take, profile=get_profile("realistic"), seed=i, offset_s=offset, out=buf)
    frames = replay_frames(parse_recording(buf.getvalue().splitlines(), "mem.hid"))
    result = _sync(take, frames)
    assert abs(result.offset_s - offset) <= 1 / 60, (CLIPS[i], offset, result)
    assert abs(result.drift_s) <= 1 / 60
    assert result.confidence > 0.5


def test_no_strike_is_refused(mocap_dir):
    take = load_take(mocap_dir / "dataset-1_walk_normal_001.bvh")
    r = synthesize_session(take, profile=get_profile("clean"), seed=0)
    with pytest.raises(SyncError, match="no fist strike"):
        _sync(take, r.frames)
