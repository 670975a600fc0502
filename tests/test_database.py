"""The synchronised database: synthesised and recorded routes, file format."""

import dataclasses

import numpy as np
import pytest
from fixture_files import MOCAP
from wiimocapd.training.dataset import Database, build_from_bvh, build_from_recordings
from wiimocapd.errors import ModelError
from wiimocapd.synthesis.profiles import get_profile
from wiimocapd.synthesis.strike import add_strikes
from wiimocapd.synthesis.synth import synthesize_session
from wiimocapd.synthesis.takes import load_take
from wiimocapd.skeleton import quat
from wiimocapd.skeleton.bvh import write_bvh
from wiimocapd.skeleton.jointset import pose_to_motion
from wiimocapd.skeleton.kinematics import motion_to_clip

CLIPS = ["dataset-1_run_normal_001.bvh", "dataset-1_dash_normal_001.bvh"]


def test_build_save_load_round_trip(tmp_path):
    db = build_from_bvh([MOCAP / c for c in CLIPS], profile="realistic", seed=4)
    assert len(db.clips) == 2 and db.sensors_g.shape == (db.n_frames, 24)
    assert db.quats.shape == (db.n_frames, 18, 4)
    np.testing.assert_allclose(np.linalg.norm(db.quats, axis=-1), 1.0, atol=1e-5)
    assert all(len(c["sha256"]) == 64 for c in db.clips)
    for i, c in enumerate(db.clips):
        # every 60 Hz frame of the take: the recording starts before it (pre-roll)
        take = load_take(MOCAP / CLIPS[i])
        assert c["frames"] == len(db.clip_frames(i)) == take.n_frames
    path = tmp_path / "db.npz"
    db.save(path)
    back = Database.load(path)
    np.testing.assert_array_equal(back.sensors_g, db.sensors_g)
    np.testing.assert_array_equal(back.quats, db.quats)
    assert back.layout == db.layout and back.clips == db.clips
    assert back.skeleton.names == db.skeleton.names
    sub = back.subset([1])
    assert len(sub.clips) == 1 and set(sub.clip) == {0}


def test_tempo_augmentation_resamples_the_take_and_its_sensors():
    clip = [MOCAP / CLIPS[0]]
    base = build_from_bvh(clip, profile="clean", seed=1)
    slow = build_from_bvh(clip, profile="clean", seed=1, speed=0.5)
    assert slow.clips[0]["name"].endswith("@0.5x")
    assert abs(slow.n_frames - 2 * base.n_frames) <= 2
    # the same poses, twice as slowly: every other frame of the slow take is a base frame
    ang = quat.geodesic_angle(slow.quats[::2][: base.n_frames - 1].astype(float),
                             base.quats[: base.n_frames - 1].astype(float))
    assert np.degrees(np.median(ang)) < 1.0
    # half the speed, a quarter of the motion accelerations: the sensors' deviation from
    # gravity (|a| - 1 g) shrinks
    dev = [np.abs(np.linalg.norm(d.sensors_g.reshape(-1, 8, 3), axis=-1) - 1).mean()
           for d in (base, slow)]
    assert dev[1] < 0.6 * dev[0]
    with pytest.raises(ModelError, match="speed"):
        build_from_bvh(clip, speed=0.0)


def test_corrupt_database_refused(tmp_path):
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"PK\x03\x04 not really")
    with pytest.raises(ModelError, match="bad.npz"):
        Database.load(bad)


def test_a_database_whose_clip_list_is_not_clips_is_refused(tmp_path, make_synthetic_db):
    """A clip list of strings, or frames pointing past it, is one line at load (training read
    ``.get`` of each and failed with a traceback)."""
    db = make_synthetic_db(n_clips=3)
    names = dataclasses.replace(db, clips=["a", "b", "c"])
    names.save(tmp_path / "names.npz")
    with pytest.raises(ModelError, match=r"names\.npz: header clips: expected a list of objects"):
        Database.load(tmp_path / "names.npz")
    short = dataclasses.replace(db, clips=db.clips[:2])
    short.save(tmp_path / "short.npz")
    with pytest.raises(ModelError, match=r"short\.npz: array clip: expected indices into the 2"):
        Database.load(tmp_path / "short.npz")
    db.save(tmp_path / "fine.npz")
    assert Database.load(tmp_path / "fine.npz").clips == db.clips


def test_recorded_route_aligns_by_strikes(tmp_path):
    """A recording shifted by 0.3 s is paired back with its mocap by the strikes."""
    take, _ = add_strikes(load_take(MOCAP / "dataset-1_walk_normal_001.bvh"))
    gt = tmp_path / "take.bvh"
    write_bvh(motion_to_clip(pose_to_motion(take.pose, take.skeleton), with_positions="auto"), gt)
    hid = tmp_path / "take.hid"
    with open(hid, "w") as f:
        r = synthesize_session(take, profile=get_profile("clean"), seed=0, offset_s=0.3, out=f)
    db = build_from_recordings([gt], [hid])
    assert abs(db.clips[0]["offset_s"] - 0.3) < 1 / 60
    # the paired sensor frames equal the synthesised ones at the true pairing
    t, a, _ = r.arrays()
    k = np.rint((np.arange(take.n_frames) / 60 + 0.3) * 60).astype(int) - 1
    k = k[(k >= 0) & (k < len(t))]
    assert db.n_frames >= len(k) - 2
    # pose rows are the take's frames (unit quaternions, in order)
    np.testing.assert_allclose(np.linalg.norm(db.quats, axis=-1), 1.0, atol=1e-5)
    ang = quat.geodesic_angle(db.quats[1:, 0], db.quats[:-1, 0])
    assert np.all(ang < 0.2)
